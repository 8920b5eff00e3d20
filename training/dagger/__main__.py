"""python -m training.dagger --checkpoint PATH --task open_box --episodes N --out STORE [--loop lockstep|processes]
                          [--seed-base 200000] [--keep-failed] [--operator realistic] [--render]

DAgger recovery data: the policy drives, the failure detector fires, the synthetic operator takes over through the
robot's takeover path, recovers, releases; the episodes go into the EpisodeStore at ``--out``. ``--policy hold``
or ``--policy drift`` replace the checkpoint with a deliberately bad policy (measurements, tests). Seeds are
``seed-base .. seed-base + episodes - 1``; a rerun skips the seeds the store has seen. One progress line per
episode on stderr; the last stdout line is one JSON summary.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from dataclasses import replace

from services.robot_sim.tasks import task_names
from services.teleop.synthetic import SYNTHETIC_CONFIGS
from shared.episodes import EpisodeStore
from training.dagger.config import DaggerConfig
from training.dagger.lockstep import collect_dagger
from training.dagger.loop import collect_over_processes
from training.dagger.policies import drift_policy, hold_policy


def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m training.dagger", description=__doc__.split("\n\n")[1])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", help="policy checkpoint (.safetensors)")
    src.add_argument("--policy", choices=("hold", "drift"), help="a deliberately bad policy instead")
    p.add_argument("--task", required=True, choices=task_names())
    p.add_argument("--episodes", type=int, required=True)
    p.add_argument("--out", required=True, help="EpisodeStore root (created if missing)")
    p.add_argument("--loop", choices=("lockstep", "processes"), default="lockstep")
    p.add_argument("--seed-base", type=int, default=200000)
    p.add_argument("--keep-failed", action="store_true", help="also store episodes whose recovery failed")
    p.add_argument("--operator", default="realistic", choices=tuple(SYNTHETIC_CONFIGS))
    p.add_argument("--drift-rate", type=float, default=0.05, help="--policy drift: x the joint speed limit")
    p.add_argument("--render", action="store_true", help="cameras in observations and episodes (on with "
                                                          "--checkpoint: the policy looks)")
    p.add_argument("--chunk-every", type=int, default=DaggerConfig.chunk_every,
                   help=f"control ticks between policy chunks (default {DaggerConfig.chunk_every})")
    p.add_argument("--device", default="auto")
    p.add_argument("--work", help="--loop processes: keep the services' logs, plans and teleop recordings here")
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error(f"--episodes: must be >= 1, got {a.episodes}")
    if a.chunk_every < 1:
        p.error(f"--chunk-every: must be >= 1, got {a.chunk_every}")
    return a


def progress(result: dict) -> None:
    print(f"[dagger] seed {result['seed']}: fired {result.get('detector_reason')} at "
          f"{result.get('detector_step')}, plan {result.get('plan_strategy')}, takeover at "
          f"{result.get('takeover_step')}, success {result.get('success')} (score {result.get('score')}), "
          f"stored {result.get('stored_index')}, {result.get('wall_s')} s", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    a = parse(argv)
    cfg = DaggerConfig(keep_failed=a.keep_failed, render=a.render or a.checkpoint is not None,
                       policy_device=a.device, chunk_every=a.chunk_every)
    cfg = cfg.with_(operator=replace(cfg.operator, synthetic=a.operator))
    policy = a.checkpoint if a.checkpoint else (hold_policy if a.policy == "hold" else drift_policy(a.drift_rate))
    seeds = range(a.seed_base, a.seed_base + a.episodes)
    store = EpisodeStore(a.out)
    if a.loop == "lockstep":
        summary = collect_dagger(policy, a.task, seeds, store, cfg, progress=progress)
    else:
        summary = collect_over_processes(a.checkpoint, a.policy, a.task, seeds, store, cfg, progress=progress,
                                         work_dir=Path(a.work) if a.work else None)
    summary.pop("results", None)
    print(json.dumps(summary, sort_keys=True), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
