"""The flow-matching VLA-style policy pi(o, l, q) -> action chunk (paper Sec. III-B), shared by training and the
inference service.

    from training.policy import PolicyModel, get_config, save_checkpoint, load_checkpoint, NormStats
"""

from training.policy.checkpoint import Checkpoint, CheckpointError, load_checkpoint, save_checkpoint
from training.policy.config import CAMERAS, PolicyConfig, config_names, get_config
from training.policy.flow import euler_integrate, flow_interpolate, flow_matching_loss, target_velocity
from training.policy.model import PolicyModel
from training.policy.stats import NormStats, denormalize_actions, normalize_actions

__all__ = [
    "CAMERAS",
    "Checkpoint",
    "CheckpointError",
    "NormStats",
    "PolicyConfig",
    "PolicyModel",
    "config_names",
    "denormalize_actions",
    "euler_integrate",
    "flow_interpolate",
    "flow_matching_loss",
    "get_config",
    "load_checkpoint",
    "normalize_actions",
    "save_checkpoint",
    "target_velocity",
]
