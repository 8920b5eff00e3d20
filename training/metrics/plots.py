"""PNG figures of the action-distribution metrics: the PCA support grid (Fig. (a)) and the per-group magnitude
KDEs (Fig. (b)). Matplotlib with the Agg backend (files only, no display)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)
import numpy as np  # noqa: E402

from training.metrics.kde import GroupKde  # noqa: E402
from training.metrics.pca_support import PcaSupport  # noqa: E402

COLOR_A, COLOR_B = "#d95f02", "#1b9e77"


def plot_pca_support(support: PcaSupport, path: str | Path, labels: tuple[str, str] = ("A", "B")) -> Path:
    """Samples on the shared PC1/PC2 plane (left) and the grid cells each source occupies (right)."""
    path = Path(path)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4.6), constrained_layout=True)
    ax0.scatter(*support.proj_a.T, s=2, alpha=0.3, color=COLOR_A, label=labels[0], rasterized=True)
    ax0.scatter(*support.proj_b.T, s=2, alpha=0.3, color=COLOR_B, label=labels[1], rasterized=True)
    ev = support.pca.explained
    ax0.set(xlabel=f"PC1 ({100 * ev[0]:.0f}%)", ylabel=f"PC2 ({100 * ev[1]:.0f}%)", title="standardised actions")
    ax0.legend(markerscale=6, loc="best")
    # 0 empty, 1 only A, 2 only B, 3 both
    code = support.cells_a.astype(int) + 2 * support.cells_b.astype(int)
    cmap = matplotlib.colors.ListedColormap(["white", COLOR_A, COLOR_B, "#7570b3"])
    ex, ey = support.edges
    ax1.pcolormesh(ex, ey, code.T, cmap=cmap, vmin=-0.5, vmax=3.5)
    n = code.shape[0]
    ax1.set(xlabel="PC1", ylabel="PC2", title=f"{n}x{n} support: IoU_PCA = {support.iou:.3f}")
    handles = [matplotlib.patches.Patch(color=c, label=t) for c, t in
               ((COLOR_A, f"only {labels[0]}"), (COLOR_B, f"only {labels[1]}"), ("#7570b3", "both"))]
    ax1.legend(handles=handles, loc="best", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_kdes(groups: dict[str, GroupKde], path: str | Path, labels: tuple[str, str] = ("A", "B")) -> Path:
    """One panel per action group: both normalised magnitude densities, their shared mass shaded, OVL."""
    path = Path(path)
    fig, axes = plt.subplots(1, len(groups), figsize=(3.6 * len(groups), 3.4), constrained_layout=True)
    for ax, (name, g) in zip(np.atleast_1d(axes), groups.items()):
        spread = [p for p in (g.p_a, g.p_b) if np.count_nonzero(p) > 1]
        for p, color, label in ((g.p_a, COLOR_A, labels[0]), (g.p_b, COLOR_B, labels[1])):
            if np.count_nonzero(p) > 1 or not spread:
                ax.plot(g.grid, p, color=color, label=label)
            else:  # a constant group (zero-bandwidth KDE): a point mass, drawn as a marked line
                x = g.grid[int(np.argmax(p))]
                ax.axvline(x, color=color, ls="--", label=f"{label} (point mass)")
        ax.fill_between(g.grid, np.minimum(g.p_a, g.p_b), color="#7570b3", alpha=0.35, label="shared")
        if spread:
            ax.set_ylim(0, 1.15 * max(p.max() for p in spread))
        ax.set(title=f"{name}: OVL = {g.ovl:.3f}", xlabel="‖standardised group‖", ylabel="density (sums to 1)")
        ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
