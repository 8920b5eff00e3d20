"""python -m training.train --stage {1,2,3} --data STORE [STORE ...] --out RUN [--config NAME] [--init CKPT]

Trains one stage of the pipeline into the run folder RUN (resumes when RUN holds a state of the same config).
Under torchrun every process runs this command (DDP). The last stdout line is one JSON object (the summary).

    python -m training.train --stage 3 --data data/r_open_box --out runs/robot_only --config cpu-robot-only
    torchrun --nproc_per_node 8 -m training.train --stage 1 --config paper-stage1 --data data/hb --out runs/s1
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

from training.policy.config import config_names, get_config
from training.train.config import get_train_config, train_config_names
from training.train.trainer import train_stage
from training.threads import set_torch_threads, thread_count


def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m training.train", description=__doc__.split("\n\n")[0])
    p.add_argument("--stage", type=int, choices=(1, 2, 3), default=None, help="default config: cpu-stage<N>")
    p.add_argument("--config", default=None, help="one of: " + ", ".join(train_config_names()))
    p.add_argument("--data", nargs="+", required=True, help="episode stores (any sources; the mix picks)")
    p.add_argument("--out", required=True, help="run folder (created; resumed when it holds a state)")
    p.add_argument("--init", default=None, help="policy checkpoint to start from (the previous stage's)")
    p.add_argument("--model", default=None,
                   help="override the config's policy model (one of: " + ", ".join(config_names()) + "); not with --init")
    p.add_argument("--steps", type=int, default=None, help="override the config's steps")
    p.add_argument("--batch-size", type=int, default=None, help="override the config's global batch size")
    p.add_argument("--seed", type=int, default=None,
                   help="override the config's seed (initialisation, batches, noise, augmentation, dropout)")
    p.add_argument("--aug-shift", type=int, default=None,
                   help="override the image shift augmentation's largest offset in pixels (0: none)")
    p.add_argument("--max-minutes", type=float, default=None, help="stop (saved, resumable) after this long")
    p.add_argument("--until-step", type=int, default=None, help="stop (saved, resumable) at this step")
    p.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N")
    p.add_argument("--threads", type=thread_count, default=None, help="torch CPU threads (default: torch's, one per core); "
                   "1 when other jobs share the cores (measured here: 0.31 s/step against 2.6 with 2 threads "
                   "beside an evaluation)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    if a.config is None and a.stage is None:
        p.error("give --stage or --config")
    try:
        cfg = get_train_config(a.config or f"cpu-stage{a.stage}")
        if a.seed is not None and a.seed < 0:
            raise ValueError(f"--seed: must be >= 0, got {a.seed}")
        if a.model is not None:
            if a.init is not None:
                raise ValueError("--model: a run started from --init keeps the init checkpoint's model")
            get_config(a.model)  # an unknown name lists the valid ones
        changes = {k: v for k, v in (("steps", a.steps), ("batch_size", a.batch_size), ("seed", a.seed),
                                     ("aug_shift_px", a.aug_shift), ("model", a.model))
                   if v is not None}
        if a.steps is not None and cfg.warmup_steps >= a.steps:
            changes["warmup_steps"] = a.steps // 10  # a shortened run keeps a proportionate warmup
        if changes:
            cfg = cfg.with_(**changes)
    except (KeyError, ValueError) as e:
        p.error(str(e).strip("'\""))
    if a.stage is not None and cfg.stage != a.stage:
        p.error(f"--stage {a.stage} does not match config {cfg.name} (stage {cfg.stage})")
    a.cfg = cfg
    return a


def main(argv=None) -> int:
    a = parse(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    set_torch_threads(a.threads)
    try:
        summary = train_stage(a.cfg, a.data, a.out, init=a.init, device=a.device, max_minutes=a.max_minutes,
                              until_step=a.until_step,
                              progress=not a.no_progress)
    except (ValueError, KeyError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
