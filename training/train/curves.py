"""Loss curves of a training run as a PNG (matplotlib, no display): loss (log scale) and learning rate per step."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_metrics(path: str | Path) -> list[dict]:
    """The rows of a metrics.jsonl; a torn last line (a kill mid-write) is skipped."""
    rows = []
    for line in Path(path).read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            continue
    return rows


def plot_curves(metrics: str | Path, out: str | Path, title: str = "") -> Path:
    rows = read_metrics(metrics)
    fig, ax = plt.subplots(figsize=(7, 3.6), dpi=100)
    if rows:
        steps = [r["step"] for r in rows]
        ax.plot(steps, [r["loss"] for r in rows], lw=1.2, color="C0", label="flow-matching loss")
        ax.set_yscale("log")
        ax2 = ax.twinx()
        ax2.plot(steps, [r["lr"] for r in rows], lw=1.0, color="C1", alpha=0.7, label="learning rate")
        ax2.set_ylabel("learning rate", color="C1")
    ax.set_xlabel("optimizer step")
    ax.set_ylabel("loss", color="C0")
    ax.set_title(title)
    fig.tight_layout()
    out = Path(out)
    tmp = out.with_name(f".{out.name}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(out)
    return out
