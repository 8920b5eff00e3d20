"""Policy evaluation in the simulator: seeded episodes scored by the tasks' 10-point rubric, lock-step in one
process (``lockstep``) or through the real services over Zenoh (``services``); ``python -m training.eval``."""

from training.eval.lockstep import LockstepEvaluator, LockstepOptions, evaluate_lockstep
from training.eval.policies import EXPERT, BatchPolicy, ExpertPolicy, make_policy
from training.eval.report import DEFAULT_SEED_BASE, eval_seeds, markdown, summary, write_report

__all__ = ["DEFAULT_SEED_BASE", "EXPERT", "BatchPolicy", "ExpertPolicy", "LockstepEvaluator", "LockstepOptions",
           "eval_seeds", "evaluate_lockstep", "make_policy", "markdown", "summary", "write_report"]
