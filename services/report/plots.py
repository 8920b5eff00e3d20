"""The run report's figures (matplotlib, Agg backend: no display needed). Each function writes one PNG."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

STAGES = (("inference_ms", "obs → chunk published (inference)"),
          ("delivery_ms", "chunk → command (robot applies it)"),
          ("total_ms", "obs → command (total)"))


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def episodes_png(results: list[dict], path: Path) -> Path:
    """Score per episode (bars, green = success), the 10-point scale."""
    fig, ax = plt.subplots(figsize=(6, 3))
    x = np.arange(len(results))
    ax.bar(x, [r["score"] for r in results], color=["tab:green" if r["success"] else "tab:gray" for r in results])
    ax.set_xticks(x, [f"seed {r['seed']}" for r in results])
    ax.set_ylim(0, 10)
    ax.set_ylabel("score (0-10)")
    ax.set_title("episodes (green: success)")
    return _save(fig, path)


def latency_png(stages: dict[str, np.ndarray], path: Path) -> Path:
    """One histogram per stage, p50 / p95 marked."""
    fig, axes = plt.subplots(1, len(STAGES), figsize=(12, 3))
    for ax, (name, title) in zip(axes, STAGES):
        v = np.asarray(stages.get(name, []), float)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("ms")
        if v.size == 0:
            ax.text(0.5, 0.5, "no samples", ha="center", va="center", transform=ax.transAxes)
            continue
        ax.hist(v, bins=min(40, max(5, v.size // 3)), color="tab:blue")
        for q, style in ((50, "-"), (95, "--")):
            p = float(np.percentile(v, q))
            ax.axvline(p, color="k", linestyle=style, linewidth=1, label=f"p{q} {p:.0f} ms")
        ax.legend(fontsize=7)
    return _save(fig, path)


def frames_png(frames: list[dict], path: Path) -> Path:
    """A strip of camera frames with their time, robot mode and episode step."""
    n = max(1, len(frames))
    fig, axes = plt.subplots(1, n, figsize=(2.2 * n, 2.2), squeeze=False)
    for ax, f in zip(axes[0], frames):
        ax.imshow(f["image"])
        ax.set_title(f"t={f['t']:.0f}s {f['mode']}\nstep {f['step']} ({f['camera']})", fontsize=7)
    for ax in axes[0]:
        ax.axis("off")
    return _save(fig, path)


def ego_png(ego: dict, path: Path) -> Path:
    """Ego frame | its GeoFormer alignment (when there is one) | the robot's top view of the same state."""
    panels = [("ego (head camera)", ego["ego"])]
    if "aligned" in ego:
        panels.append(("ego aligned to the robot view (GeoFormer)", ego["aligned"]))
    panels.append(("robot top camera, same state", ego["top"]))
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3))
    for ax, (title, img) in zip(np.atleast_1d(axes), panels):
        ax.imshow(img)
        ax.set_title(title, fontsize=8)
        ax.axis("off")
    return _save(fig, path)
