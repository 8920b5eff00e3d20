"""The whole pipeline at test scale: stage 1 on broad ego, GeoFormer alignment of task ego, stage 2 co-training at
1:1:1, DAgger in the lock-step loop, stage 3, lock-step evaluation; then the final checkpoint is served by a real
inference process over HTTP. The stores are small synthetic ones (generation has its own tests); everything that
runs on them is the real code."""

import json

import httpx
import numpy as np
import pytest

from shared.episodes import Episode, EpisodeStore
from tests.conftest import free_port, spawn, stop, wait_line
from tests.training.synthetic_store import write_store
from training.pipeline.ablation import ROWS, markdown, merge_rows, slug
from training.pipeline.config import get_pipeline_config
from training.pipeline.run import data_stores, run_pipeline
from training.policy import load_checkpoint

CAMS = ("top", "wrist_left", "wrist_right")


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    st = data_stores(root, "open_box")
    write_store(st["HB"], "HB", [30, 20], source_k=0, cameras=("ego",))
    write_store(st["HT"], "HT", [25, 25], source_k=1, cameras=("ego",))
    write_store(st["G"], "G", [30], source_k=2, cameras=CAMS)
    write_store(st["R"], "R", [30, 30], source_k=3, cameras=CAMS)
    return root


def test_all_stages_then_served_by_the_inference_service(data_root, tmp_path):
    cfg = get_pipeline_config("test")
    out = tmp_path / "run"
    steps = ["stage1", "geoformer", "align", "stage2", "dagger", "stage3", "eval"]
    result = run_pipeline(cfg, "open_box", data_root, out, steps=steps, device="cpu", progress=False,
                          log=lambda _: None)
    assert result["done"] and list(result["steps"]) == steps
    # GeoFormer was trained on this task's unpaired HT-ego / R frames (held out by episode), then frozen
    geo = result["steps"]["geoformer"]
    assert geo["frames"]["ego"][0] > 0 and geo["frames"]["robot"][1] > 0 and geo["iterations"] == 2
    # alignment with it wrote every HT episode into the store named after the model; frames changed, nothing else
    assert result["steps"]["align"]["store"] == str(data_stores(data_root, "open_box", geo["checkpoint"])["HT_aligned"])
    aligned = EpisodeStore(result["steps"]["align"]["store"], create=False)
    assert len(aligned.episode_indices()) == 2
    raw = Episode(data_stores(data_root, "open_box")["HT"] / "episodes" / "episode_000000")
    al = Episode(aligned.episodes_dir / "episode_000000")
    assert np.array_equal(raw.action, al.action) and not np.array_equal(raw.frame("ego", 3), al.frame("ego", 3))
    # each stage starts from the one before and trains on its own data
    s2 = load_checkpoint(out / "stage2" / "policy.safetensors")
    s3 = load_checkpoint(out / "stage3" / "policy.safetensors")
    assert s2.extra["init"].endswith("stage1/policy.safetensors") and s2.extra["frames_per_source"] == \
        {"HT": 50, "G": 30, "R": 60}
    assert s3.extra["init"].endswith("stage2/policy.safetensors") and s3.extra["trained"] is True
    ev = result["steps"]["eval"]
    assert ev["evaluator"] == "lockstep" and ev["episodes_n"] == 1 and 0 <= ev["mean_score"] <= 10
    assert json.loads((out / "pipeline.json").read_text())["steps"]["stage3"]["step"] == 4
    # a rerun skips everything that is complete
    again = run_pipeline(cfg, "open_box", data_root, out, steps=["stage1", "stage2", "stage3"], device="cpu",
                         progress=False, log=lambda _: None)
    assert again["steps"]["stage3"]["step"] == 4
    # the evaluation is journalled: run again, it reuses its episode instead of rolling it out twice
    journal = out / "eval" / "episodes.jsonl"
    assert len(journal.read_text().splitlines()) == 1
    # (and DAgger, every seed collected already, keeps the collection's figures rather than "0 episodes run")
    re_eval = run_pipeline(cfg, "open_box", data_root, out, steps=["dagger", "eval"], device="cpu", progress=False,
                           log=lambda _: None)
    assert re_eval["steps"]["eval"]["mean_score"] == ev["mean_score"]
    assert re_eval["steps"]["eval"]["wall_s"] == ev["wall_s"] > 0  # the rollouts' cost, not the reuse's
    assert re_eval["steps"]["dagger"] == result["steps"]["dagger"] and result["steps"]["dagger"]["episodes_run"] == 1
    assert len(journal.read_text().splitlines()) == 1

    port, ws = free_port(), free_port()
    server = spawn("services.inference", "--no-zenoh", "--port", str(port), "--ws-port", str(ws),
                   "--checkpoint", str(out / "stage3" / "policy.safetensors"), "--device", "cpu")
    try:
        wait_line(server, "READY", timeout=90)
        health = httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=10).json()
        assert health["trained"] is True
        rng = np.random.default_rng(0)
        body = {"state": rng.uniform(-0.1, 0.1, 24).tolist(), "prompt": "open the box",
                "images": {c: rng.integers(0, 255, (48, 64, 3)).tolist() for c in CAMS}}
        r = httpx.post(f"http://127.0.0.1:{port}/v1/act", json=body, timeout=30)
        assert r.status_code == 200, r.text
        actions = np.asarray(r.json()["actions"])
        assert actions.shape == (50, 24) and np.isfinite(actions).all()
    finally:
        stop(server)


def test_ablation_rows_and_table():
    assert list(ROWS)[0] == "R" and ROWS["+ HB (full)"]["stage1"] and not ROWS["R"]["dagger"]
    assert slug("+ HT aligned") == "ht_aligned"
    md = markdown({"task": "open_box", "config": "test", "rows": [
        {"row": "R", "success_rate": 0.4, "mean_score": 6.25, "episodes": 10, "evaluator": "lockstep",
         "wall_s": 12.0}]})
    assert "| R | 40 % | 17–69 % | 6.25 | 10 | — | — | lockstep | 12 |" in md  # Wilson 4/10: 16.8-68.7 %
    # rows of an earlier call stay, in the table's order; a row run again replaces its old entry
    earlier = [{"row": "+ HT aligned", "success_rate": 0.15}, {"row": "R", "success_rate": 0.3}]
    merged = merge_rows(earlier, [{"row": "R", "success_rate": 0.35}, {"row": "R + DAgger", "success_rate": 0.4}])
    assert [(r["row"], r["success_rate"]) for r in merged] == [("R", 0.35), ("R + DAgger", 0.4), ("+ HT aligned", 0.15)]


def test_a_run_beside_another_on_the_same_out_keeps_its_steps(data_root, tmp_path):
    """Two pipeline calls on one ``out`` at once (e.g. ``align`` beside ``stage1``): each writes only the steps it
    completed into pipeline.json, so neither erases the other's record."""
    cfg = get_pipeline_config("test")
    out = tmp_path / "run"
    record = out / "pipeline.json"
    calls = []

    def other_run_writes(_msg):  # after this call's first step, "another process" records its own step
        calls.append(_msg)
        if len(calls) == 1:
            r = json.loads(record.read_text())
            r["steps"]["align"] = {"wall_s": 1.0, "store": "elsewhere"}
            record.write_text(json.dumps(r))

    run_pipeline(cfg, "open_box", data_root, out, steps=["stage1", "stage3"], device="cpu", progress=False,
                 log=other_run_writes)
    steps = json.loads(record.read_text())["steps"]
    assert set(steps) == {"stage1", "align", "stage3"} and steps["align"]["store"] == "elsewhere"
    assert not record.with_suffix(".json.tmp").exists()
