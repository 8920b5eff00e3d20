"""Chunk executor: keeps the planned command for each future control tick, merging new chunks with paper eq. (19),
Appendix A.

Time is in control ticks. A chunk computed from the observation published at tick ``s`` (its ``obs_seq``) holds
actions for ticks s+1, s+2, ... (the observation is published after tick s's command was sent, so the first
command it can drive is the next one). When it is submitted before tick ``t_now`` runs, the steps for ticks
before t_now are already in the past: they are skipped, not replayed (latency-aware start). The plan in force
started at tick t with H steps; the new chunk arrives at t' = t_now and overlaps it for
N_ov = ``overlap_steps(H, t, t')`` = H + t - t' ticks (capped at the new chunk's remaining steps), which are
blended by ``blend_chunks``; after the window the new chunk alone is executed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot_runtime.blending import blend_chunks, overlap_steps


@dataclass(frozen=True)
class SubmitResult:
    accepted: bool
    skipped: int = 0  # steps of the new chunk that were already in the past
    n_overlap: int = 0  # blended steps (N_ov)
    reason: str = ""  # why it was not accepted


class ChunkExecutor:
    """The executed plan: ``plan[i]`` is the command for tick ``start + i``."""

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        self._plan: np.ndarray | None = None
        self._start = 0
        self.active_seq: int | None = None  # chunk whose actions are executed (or the "old" one in a window)
        self._pending_seq: int | None = None  # chunk being blended in; becomes active at ``_switch_tick``
        self._switch_tick = 0

    def submit(self, actions: np.ndarray, first_tick: int, t_now: int, seq: int) -> SubmitResult:
        """Merge a chunk whose step 0 is meant for ``first_tick``; ``t_now`` is the next tick to execute."""
        actions = np.asarray(actions, np.float64)
        if actions.ndim != 2 or actions.shape[0] < 1:
            return SubmitResult(False, reason=f"actions must be (H, D) with H >= 1, got shape {actions.shape}")
        if first_tick > t_now:  # a chunk from the future: start it now rather than idle until then
            first_tick = t_now
        skipped = t_now - first_tick
        if skipped >= actions.shape[0]:
            return SubmitResult(False, skipped=skipped,
                                reason=f"stale: all {actions.shape[0]} steps are in the past ({skipped} ticks late)")
        new = actions[skipped:]
        merged = new.copy()
        n_ov = 0
        if self._plan is not None:
            # a longer old plan than the new chunk: the tail beyond the new chunk is dropped (the new one wins)
            n_ov = min(overlap_steps(len(self._plan), self._start, t_now), len(new))
        if n_ov:
            old = self._plan[t_now - self._start:]
            merged[:n_ov] = blend_chunks(old[:n_ov], new[:n_ov])
        self._roll_active(t_now)
        self._plan, self._start = merged, t_now
        if self.active_seq is None or n_ov == 0:
            self.active_seq, self._pending_seq = seq, None
        else:
            if self._pending_seq is not None:  # mid-window: the chunk being blended in is now the "old" one
                self.active_seq = self._pending_seq
            self._pending_seq, self._switch_tick = seq, t_now + n_ov
        return SubmitResult(True, skipped=skipped, n_overlap=n_ov)

    def action_at(self, tick: int) -> np.ndarray | None:
        """The planned command for ``tick`` (None once the plan is exhausted or before it starts)."""
        self._roll_active(tick)
        if self._plan is None:
            return None
        i = tick - self._start
        if 0 <= i < len(self._plan):
            return self._plan[i].copy()
        return None

    def _roll_active(self, tick: int) -> None:
        """After the overlap window the new chunk becomes the active one."""
        if self._pending_seq is not None and tick >= self._switch_tick:
            self.active_seq, self._pending_seq = self._pending_seq, None
