"""The ``--threads N`` option every training, alignment and evaluation command shares: one argparse type (an
integer >= 1, else argparse's usage error naming the flag) and one setter (None keeps torch's default, one
thread per core). Imports torch only when a count is set, so parsing stays light."""

from __future__ import annotations

import argparse


def thread_count(text: str) -> int:
    """argparse ``type=``: a torch CPU thread count, an integer >= 1."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {n}")
    return n


def set_torch_threads(n: int | None) -> None:
    """torch's intra-op CPU threads; None leaves torch's default."""
    if n is not None:
        import torch  # noqa: PLC0415

        torch.set_num_threads(thread_count(str(n)))
