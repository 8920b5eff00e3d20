"""The progressive pipeline of paper Alg. 1, one call: data -> stage 1 -> GeoFormer alignment -> stage 2 -> DAgger
-> stage 3 -> evaluation. Every step is resumable and skipped when its output is complete, so running the same
command again after a kill (or at the next working period) goes on where it stopped.

Layout (``data_root`` shared between runs, ``out`` per run):

    data_root/hb                      broad ego (HB), every task family         training.data.generate
    data_root/<task>/{ht,g,r}         task ego, glove, robot demonstrations     training.data.generate
    data_root/<task>/ht_aligned_<model digest>  HT, every ego frame aligned   training.geoformer.align_dataset
    out/geoformer                     GeoFormer trained on unpaired HT-ego / R frames     training.geoformer.train
    out/stage1, out/stage2, out/stage3  training runs (policy.safetensors, metrics, loss.png)   training.train
    out/dagger                        intervention-tagged recoveries of the stage-2 policy      training.dagger
    out/eval                          lock-step rollouts of the final policy (resumable journal) training.eval
    out/pipeline.json                 what each step did and what it cost (wall seconds)
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from shared.episodes import EpisodeStore
from training.dagger.config import DaggerConfig
from training.dagger.lockstep import collect_dagger
from training.data.generate.shards import run_shard
from training.data.generate.sources import BROAD, GenConfig
from training.eval.lockstep import LockstepOptions, evaluate_lockstep
from training.eval.report import eval_seeds, print_progress, write_report
from training.digest import file_digest
from training.geoformer.aligner import DEFAULT_CHECKPOINT
from training.geoformer.align_dataset import main as align_main
from training.pipeline.config import PipelineConfig
from training.pipeline.geoformer_step import train_geoformer
from training.train.config import get_train_config
from training.train.trainer import POLICY, train_stage

STEPS = ("data", "stage1", "geoformer", "align", "stage2", "dagger", "stage3", "eval")
DAGGER_SEED_BASE = 200_000


def data_stores(data_root: str | Path, task: str, geoformer: str | Path | None = None) -> dict[str, Path]:
    """The stores of ``task`` under ``data_root``; HT_aligned is per GeoFormer model (its digest in the name), so
    runs aligning with different models never mix their frames in one store."""
    root = Path(data_root)
    model = Path(geoformer) if geoformer else DEFAULT_CHECKPOINT
    digest = file_digest(model)[1][:12] if model.is_file() else "missing-model"
    return {"HB": root / "hb", "HT": root / task / "ht", "G": root / task / "g", "R": root / task / "r",
            "HT_aligned": root / task / f"ht_aligned_{digest}"}


def generate_data(cfg: PipelineConfig, task: str, stores: dict[str, Path], progress: bool) -> dict:
    """Each source's store up to its budget (the generator skips complete episodes)."""
    gen = GenConfig(hw=cfg.image_hw)
    out = {}
    for source in ("HB", "HT", "G", "R"):
        n = cfg.episodes[source]
        if n:
            out[source] = run_shard(stores[source], source, BROAD if source == "HB" else task, n, cfg=gen,
                                    progress=progress)
    return out


def align_ht(stores: dict[str, Path], geoformer: str | None, device: str, progress: bool = True) -> dict:
    """GeoFormer-align every HT ego frame into ``HT_aligned`` (resumable; the frozen model of ``geoformer``)."""
    argv = [str(stores["HT"]), str(stores["HT_aligned"]), "--device", device,
            "--checkpoint", str(geoformer or DEFAULT_CHECKPOINT)] + ([] if progress else ["--no-progress"])
    code = align_main(argv)
    if code != 0:
        raise RuntimeError(f"align_dataset exited with {code}")
    return {"store": str(stores["HT_aligned"]), "episodes": len(EpisodeStore(stores["HT_aligned"]).episode_indices())}


def _stage(name: str, cfg: PipelineConfig, data: Sequence[Path], out: Path, init: Path | None, device: str,
           max_minutes: float | None, progress: bool, mix: dict | None = None) -> dict:
    tc = get_train_config(getattr(cfg, name))
    if mix is not None:
        tc = tc.with_(mix=mix)
    if cfg.train_seed:
        tc = tc.with_(seed=cfg.train_seed)
    have = [p for p in data if p.is_dir()]
    return train_stage(tc, have, out / name, init=str(init) if init else None, device=device,
                       max_minutes=max_minutes, progress=progress)


def run_pipeline(cfg: PipelineConfig, task: str, data_root: str | Path, out: str | Path, *,
                 steps: Sequence[str] = STEPS, stage2_sources: Sequence[str] = ("HT_aligned", "G", "R"),
                 geoformer: str | None = None, device: str = "auto",
                 max_minutes: float | None = None, progress: bool = True, eval_workers: int = 1,
                 log: Callable[[str], None] = print) -> dict:
    """Run the named ``steps`` in order; a training stage that has not finished (``max_minutes``) stops the
    pipeline there with ``"done": false`` (run it again to go on). Stage 2 co-trains on ``stage2_sources`` (of HT,
    HT_aligned, G, R) with equal weight each, so every batch is ~1:1:1 (paper Appendix); stage 3 refines on R plus
    the DAgger recoveries when the dagger step is part of the run."""
    bad = [s for s in steps if s not in STEPS]
    if bad:
        raise ValueError(f"steps: unknown {bad}; valid: {', '.join(STEPS)}")
    bad = [s for s in stage2_sources if s not in ("HT", "HT_aligned", "G", "R")]
    if bad or not stage2_sources:
        raise ValueError(f"stage2_sources: unknown {bad}; valid: HT, HT_aligned, G, R")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    record_file = out / "pipeline.json"
    record = json.loads(record_file.read_text()) if record_file.is_file() else {"task": task, "steps": {}}
    record |= {"config": cfg.name, "task": task, "data_root": str(data_root), "train_seed": cfg.train_seed}

    mine: dict[str, dict] = {}  # the steps this call completed

    def done(step: str, result: dict, t0: float) -> None:
        # a training stage reports its own wall time over all its resumes (and keeps it when copied or skipped);
        # steps another run of the same ``out`` recorded meanwhile (e.g. align beside stage 1) are kept
        mine[step] = {"wall_s": round(time.monotonic() - t0, 1), **result}
        if record_file.is_file():
            record["steps"] = json.loads(record_file.read_text()).get("steps", {})
        record["steps"] |= mine
        tmp = record_file.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(record, indent=2, default=str))
        os.replace(tmp, record_file)  # a reader (or a run beside this one) never sees half a file
        state = "done" if result.get("done", True) else f"stopped at step {result.get('step')} (run again to go on)"
        log(f"pipeline: {step} {state} after {time.monotonic() - t0:.0f} s")

    ckpt = {n: out / n / POLICY for n in ("stage1", "stage2", "stage3")}
    for step in (s for s in STEPS if s in steps):
        t0 = time.monotonic()
        trained = out / "geoformer" / "done.json"
        if geoformer is None and trained.is_file():  # this run's own GeoFormer, frozen after its step
            geoformer = json.loads(trained.read_text())["checkpoint"]
        stores = data_stores(data_root, task, geoformer)
        if step == "data":
            result = generate_data(cfg, task, stores, progress)
        elif step == "geoformer":
            if trained.is_file():
                result = json.loads(trained.read_text())
            elif cfg.geoformer_config is None or geoformer:
                result = {"skipped": f"aligning with {geoformer or 'the shipped model'}"}
            else:
                result = train_geoformer(stores["HT"], stores["R"], task, out / "geoformer", cfg.geoformer_config,
                                         cfg.geoformer_iterations, device=device)
                geoformer = result["checkpoint"]
        elif step == "align":
            result = align_ht(stores, geoformer, device, progress)
        elif step in ("stage1", "stage2", "stage3"):
            data = {"stage1": [stores["HB"]], "stage2": [stores[s] for s in stage2_sources],
                    "stage3": [stores["R"]] + ([out / "dagger"] if "dagger" in steps else [])}[step]
            mix = {s.split("_")[0]: 1.0 for s in stage2_sources} if step == "stage2" else None
            init = {"stage1": None, "stage2": ckpt["stage1"], "stage3": ckpt["stage2"]}[step]
            if init is not None and not init.is_file():
                init = None  # the earlier stage was not part of this run: start from scratch (the ablations do)
            result = _stage(step, cfg, data, out, init, device, max_minutes, progress, mix)
            if not result["done"]:
                done(step, result, t0)
                return {**record, "done": False, "stopped_at": step}
        elif step == "dagger":
            store = EpisodeStore(out / "dagger")
            dcfg = DaggerConfig(render=True, image_hw=cfg.image_hw, policy_device=device)
            seeds = range(DAGGER_SEED_BASE, DAGGER_SEED_BASE + cfg.dagger_episodes)
            result = collect_dagger(str(ckpt["stage2"]), task, seeds, store, dcfg)
            result.pop("results", None)
            earlier = record["steps"].get("dagger")
            if result["episodes_run"] == 0 and isinstance(earlier, dict) and earlier.get("episodes_run"):
                result = earlier  # every seed was collected before: keep that collection's figures and wall time
        else:  # eval
            final = next((ckpt[n] for n in ("stage3", "stage2", "stage1") if ckpt[n].is_file()), None)
            if final is None:
                raise RuntimeError("eval: no trained stage checkpoint in this run")
            report = evaluate_lockstep(str(final), task, eval_seeds(cfg.eval_episodes),
                                       options=LockstepOptions(max_steps=cfg.max_eval_steps), device=device,
                                       progress=print_progress, journal_dir=out / "eval", workers=eval_workers)
            write_report(report, out / "eval")
            result = {k: report[k] for k in ("evaluator", "mean_score", "success_rate", "episodes_n", "checkpoint")}
            # what the rollouts cost when they ran (episodes reused from the journal included), not this call's time
            result["wall_s"] = round(sum(e["wall_s"] for e in report["episodes"]), 1)
        done(step, result, t0)
    return {**record, "done": True}
