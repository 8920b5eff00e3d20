"""The study's outputs: a Markdown table of the arms and a PNG of held-out PSNR and coverage against iteration.

matplotlib is not in the environment, so the chart is drawn with OpenCV (lines, ticks, labels) and written as PNG.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207), (0, 0, 0), (174, 199, 232)]  # RGB


def read_curve(root: Path, arm: str) -> list[dict]:
    path = root / arm / "curve.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.exists() else []


def summary(curve: list[dict], c_min: float, c_max: float) -> dict:
    """Final and best held-out PSNR / SSIM, final coverage, whether coverage left [c_min, c_max] after warm-up,
    and the PSNR at the step the unpaired selection picked (``selected`` rows, when the run logged them)."""
    last = curve[-1]
    best = max(curve, key=lambda r: r["psnr"])
    late = [r for r in curve if r["step"] >= curve[-1]["step"] // 4]
    left = sum(not c_min <= r["eval_coverage"] <= c_max for r in late)
    return {"steps": last["step"], "final_psnr": last["psnr"], "final_ssim": last["ssim"],
            "best_psnr": best["psnr"], "best_step": best["step"], "final_cov": last["eval_coverage"],
            "min_late_psnr": min(r["psnr"] for r in late), "cov_out_of_range": f"{left}/{len(late)}"}


def markdown_table(rows: list[tuple[str, str, dict]]) -> str:
    head = ("| arm | settings | iters | final PSNR | final SSIM | best PSNR (iter) | min PSNR after 1/4 | final cov |"
            " evals with cov outside [0.4, 0.8] after 1/4 |\n|---|---|---|---|---|---|---|---|---|\n")
    lines = [f"| {arm} | {settings} | {s['steps']} | {s['final_psnr']:.2f} | {s['final_ssim']:.3f} | "
             f"{s['best_psnr']:.2f} ({s['best_step']}) | {s['min_late_psnr']:.2f} | {s['final_cov']:.2f} | "
             f"{s['cov_out_of_range']} |" for arm, settings, s in rows]
    return head + "\n".join(lines) + "\n"


def _panel(curves: dict[str, list[dict]], key: str, size: tuple[int, int], y_range: tuple[float, float],
           title: str, hlines: dict[str, float]) -> np.ndarray:
    h, w = size
    img = np.full((h, w, 3), 255, np.uint8)
    left, right, top, bottom = 60, 20, 30, 40
    x_max = max(max(r["step"] for r in c) for c in curves.values() if c) or 1
    y0, y1 = y_range
    px = lambda s: int(left + (w - left - right) * s / x_max)                      # noqa: E731
    py = lambda v: int(top + (h - top - bottom) * (1 - (v - y0) / (y1 - y0)))       # noqa: E731
    cv2.rectangle(img, (left, top), (w - right, h - bottom), (0, 0, 0), 1)
    for k in range(6):
        v, s = y0 + (y1 - y0) * k / 5, x_max * k / 5
        cv2.putText(img, f"{v:.1f}", (5, py(v) + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, f"{int(s)}", (px(s) - 12, h - bottom + 15), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1,
                    cv2.LINE_AA)
    for k, (label, v) in enumerate(sorted(hlines.items(), key=lambda kv: kv[1])):
        cv2.line(img, (left, py(v)), (w - right, py(v)), (160, 160, 160), 1, cv2.LINE_AA)
        (tw, _), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.35, 1)
        cv2.putText(img, label, (w - right - tw - 4, py(v) + (-3 if k % 2 == 0 else 12)), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (110, 110, 110), 1,
                    cv2.LINE_AA)
    for i, (arm, curve) in enumerate(curves.items()):
        pts = np.array([(px(r["step"]), py(min(max(r[key], y0), y1))) for r in curve if key in r], np.int32)
        if len(pts) > 1:
            cv2.polylines(img, [pts], False, COLOURS[i % len(COLOURS)], 2, cv2.LINE_AA)
    cv2.putText(img, title, (left, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "iteration", (w // 2 - 30, h - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def plot(curves: dict[str, list[dict]], path: Path, baselines: dict | None = None, c_range=(0.4, 0.8)) -> None:
    """Two panels (held-out PSNR, held-out coverage) against iteration, one colour per arm, and a legend."""
    hl = {f"{k} {v['psnr']:.2f}": v["psnr"] for k, v in (baselines or {}).items()
          if k in ("raw", "orb_ransac", "project_inpaint")}
    top = _panel(curves, "psnr", (320, 900), (2.0, 16.0), "held-out PSNR [dB] vs the robot view (sim pairs)", hl)
    bottom = _panel(curves, "eval_coverage", (260, 900), (0.0, 1.0), "held-out coverage (unpaired frames)",
                    {"c_min": c_range[0], "c_max": c_range[1]})
    col = max(cv2.getTextSize(a, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)[0][0] for a in curves) + 60
    cols = max(1, 840 // col)
    legend = np.full((22 * (-(-len(curves) // cols)) + 10, 900, 3), 255, np.uint8)
    for i, arm in enumerate(curves):
        x, y = 60 + col * (i % cols), 18 + 22 * (i // cols)
        cv2.line(legend, (x, y - 4), (x + 30, y - 4), COLOURS[i % len(COLOURS)], 3, cv2.LINE_AA)
        cv2.putText(legend, arm, (x + 38, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(np.concatenate([top, bottom, legend]), cv2.COLOR_RGB2BGR))
