"""Flow matching for action chunks (paper Sec. III-B: "the same flow-matching loss [pi0, pi05]").

Convention (rectified flow, as in the design notes): x0 ~ N(0, I) is noise, x1 the (normalised) action chunk,

    x_t = t * x1 + (1 - t) * x0,        target velocity  u = d x_t / d t = x1 - x0,        t in [0, 1].

The action expert v_theta(x_t, t | o, l, q) regresses u; at inference x is integrated from noise at t = 0 to an
action chunk at t = 1 with N Euler steps. (pi0's code uses the mirrored convention x_t = t*noise + (1-t)*actions
and integrates from t = 1 down to 0; the two are the same model under t -> 1 - t, u -> -u.)
"""

from __future__ import annotations

from typing import Callable

import torch


def flow_interpolate(x0: torch.Tensor, x1: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """The probability path x_t = t*x1 + (1-t)*x0 (Sec. III-B flow-matching objective; pi0's path for A^tau).

    ``t`` has shape (B,) and broadcasts over the chunk dimensions.
    """
    tt = t.reshape(-1, *([1] * (x1.dim() - 1))).to(x1.dtype)
    return tt * x1 + (1.0 - tt) * x0


def target_velocity(x0: torch.Tensor, x1: torch.Tensor) -> torch.Tensor:
    """u(x_t | x1) = x1 - x0, the velocity of the straight path above."""
    return x1 - x0


def flow_matching_loss(v_pred: torch.Tensor, x0: torch.Tensor, x1: torch.Tensor,
                       pad: torch.Tensor | None = None) -> torch.Tensor:
    """Flow-matching loss of Sec. III-B (pi0's L^tau): mean over chunk steps of || v_theta - (x1 - x0) ||^2 / d_a.

    ``v_pred``, ``x0``, ``x1``: (B, H, d_a). ``pad``: optional (B, H) bool, True where a chunk step lies past the
    end of its episode; those steps do not count. Returns a scalar.
    """
    err = (v_pred - target_velocity(x0, x1)).pow(2).mean(dim=-1)  # (B, H)
    if pad is None:
        return err.mean()
    keep = (~pad).to(err.dtype)
    return (err * keep).sum() / keep.sum().clamp_min(1.0)


def sample_flow_time(n: int, alpha: float, beta: float, generator: torch.Generator | None = None,
                     device: torch.device | str = "cpu") -> torch.Tensor:
    """Training times t = 1 - (0.999 s + 0.001), s ~ Beta(alpha, beta): pi0's schedule, which puts more weight on
    the noisy end of the path (t near 0 in this convention)."""
    if generator is None:
        s = torch.distributions.Beta(alpha, beta).sample((n,)).to(device)
    else:  # torch's Beta sampler takes no generator: Beta(a, b) = G_a / (G_a + G_b) with G ~ Gamma(., 1)
        gd = generator.device
        g1 = torch._standard_gamma(torch.full((n,), float(alpha), device=gd), generator=generator)
        g2 = torch._standard_gamma(torch.full((n,), float(beta), device=gd), generator=generator)
        s = (g1 / (g1 + g2)).to(device)
    return 1.0 - (0.999 * s + 0.001)


def euler_integrate(velocity: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], x0: torch.Tensor,
                    num_steps: int) -> torch.Tensor:
    """Integrate dx/dt = velocity(x, t) from t = 0 to 1 with ``num_steps`` explicit Euler steps of dt = 1/N."""
    if num_steps < 1:
        raise ValueError(f"num_steps must be >= 1, got {num_steps}")
    x, dt = x0, 1.0 / num_steps
    for i in range(num_steps):
        t = torch.full((x.shape[0],), i * dt, device=x.device, dtype=x.dtype)
        x = x + dt * velocity(x, t)
    return x
