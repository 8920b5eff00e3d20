"""One generation job -> committed episodes, for each of the four sources (paper Alg. 1: D_HB, D_HT, D_G, D_R).

A job is (source, task, index); its seed is ``job_seed`` (the base seed, an offset per source, the index), so a
job makes the same episodes wherever and whenever it runs. Every episode carries ``meta["job"]`` (source, task,
index, seed) and, for human sources, its segment number and the recording's segment count: that is how a resumed
or sharded run knows what is already in the store (``shards.done_jobs``).

Human sources: recording -> defects (``training.data.defects.inject_defects``, when that module exists and
``defects`` is on) -> curation (``training.data.curation.curate``, when it exists; else the whole recording) ->
retargeting through the teleop library -> episodes (``convert``). R: the scripted expert on the physical robot.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from services.robot_sim.config import SimConfig
from services.robot_sim.expert import run_expert_episode
from services.robot_sim.tasks import make_task
from services.robot_sim.tasks.variation import OperatorVariation
from shared.episodes import EpisodeStore
from training.data.generate import convert
from training.data.generate.hb import PRIMITIVES, make_broad_recording
from training.data.generate.ht import make_task_recording
from training.data.recording import HumanRecording

try:  # tracking dropouts, timestamp jitter, walking, blur (training/data/defects.py, another engineer's module)
    from training.data.defects import inject_defects
except ImportError:  # pragma: no cover - depends on the tree's state
    inject_defects = None

SOURCE_SEED_OFFSET = {"HB": 3_000_000, "HT": 1_000_000, "G": 2_000_000, "R": 0}
TASKS = ("pick_place", "open_box")
BROAD = "broad"  # HB's task name: its primitives are drawn per episode
# paper Appendix "Task-aligned data composition": 1,000 ego : 1,000 glove : 110 robot per task; the broad corpus
# much larger. Defaults scaled by 1/10 (sizes are a command-line choice).
DEFAULT_EPISODES = {"HT": 100, "G": 100, "R": 11, "HB": 1000}


@dataclass(frozen=True)
class GenConfig:
    hw: tuple[int, int] = (96, 128)
    seed: int = 0
    defects: bool = True  # inject the defects curation exists for (only where training.data.defects exists)
    defect_rates: dict = field(default_factory=dict)  # passed to inject_defects (its defaults when empty)
    curation: object = None  # a CurationConfig (curate's default when None)
    primitives: tuple[str, ...] = tuple(PRIMITIVES)  # HB: the primitives drawn from
    # the expert's operator-like variation (pace, pauses, free-space targets; seeded per job): R's episodes and the
    # plans the avatar performs for HT / G. None: the plan as written (every episode of a scene the same path).
    variation: OperatorVariation | None = OperatorVariation()


def check_job(source: str, task: str) -> None:
    if source not in SOURCE_SEED_OFFSET:
        raise ValueError(f"source: expected one of {list(SOURCE_SEED_OFFSET)}, got {source!r}")
    valid = (BROAD,) if source == "HB" else TASKS
    if task not in valid:
        raise ValueError(f"task: source {source} takes {list(valid)}, got {task!r}")


def job_seed(source: str, index: int, base: int = 0) -> int:
    return int(base) + SOURCE_SEED_OFFSET[source] + int(index)


def human_recording(source: str, task: str, seed: int, cfg: GenConfig) -> HumanRecording:
    if source == "HB":
        return make_broad_recording(seed, hw=cfg.hw, primitives=cfg.primitives)
    return make_task_recording(source, task, seed, hw=cfg.hw, variation=cfg.variation)


class _Tagged:
    """An EpisodeStore whose new episodes carry extra metadata (the job), for ``run_expert_episode``."""

    def __init__(self, store: EpisodeStore, **meta):
        self.store, self.meta, self.writers = store, meta, []

    def begin_episode(self, **kw):
        self.writers.append(self.store.begin_episode(**kw, **self.meta))
        return self.writers[-1]


def run_job(store: EpisodeStore, source: str, task: str, index: int, cfg: GenConfig = GenConfig(),
            skip_segments=frozenset()) -> list[Path]:
    """Generate job (source, task, index) into ``store``; returns the committed episode folders."""
    check_job(source, task)
    seed = job_seed(source, index, cfg.seed)
    job = {"source": source, "task": task, "index": int(index), "seed": seed}
    if source == "R":
        tagged = _Tagged(store, job=job, segment=0, segments_total=1,
                         object_categories=list(make_task(task).object_categories))
        run_expert_episode(SimConfig(task=task, image_hw=tuple(cfg.hw)), seed, store=tagged, variation=cfg.variation)
        return [w.committed_path for w in tagged.writers if w.committed_path is not None]
    rec = human_recording(source, task, seed, cfg)
    defects = None
    if cfg.defects and inject_defects is not None:
        rng = np.random.default_rng([seed, 97])
        rec = inject_defects(rec, rng, cfg.defect_rates) if cfg.defect_rates else inject_defects(rec, rng)
        defects = rec.meta.get("defects")
    segments, report = convert.segments_of(rec, cfg.curation)
    if not segments:  # curation kept nothing (a resumed run redoes such a job, and again keeps nothing)
        return []
    actions = convert.retarget_timeline(rec)
    return convert.write_episodes(store, rec, segments, actions, skip=skip_segments, job=job, seed=seed,
                                  curation=report, defects_injected=defects is not None,
                                  curation_applied=convert.curate is not None)
