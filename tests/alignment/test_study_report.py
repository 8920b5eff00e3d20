"""The study's arms, its summary table and its chart (no training: curves written by hand)."""

import json

import cv2
import pytest

from training.geoformer.study import ARMS, arm_config, report
from training.geoformer.study_report import markdown_table, plot, summary


def curve(psnrs, covs, every=50):
    return [{"step": i * every, "psnr": p, "ssim": 0.5, "eval_coverage": c} for i, (p, c) in enumerate(zip(psnrs, covs))]


def test_arms_are_named_configs_and_the_paper_arm_keeps_the_paper_rates():
    paper = arm_config("paper-lr")
    assert (paper.lr_predictor, paper.lr_critic, paper.height, paper.adv_scale) == (1e-6, 1e-6, 120, "none")
    assert arm_config("default", iterations=1200).iterations == 1200
    assert arm_config("rms").adv_scale == "rms" and "sim-small-old" in ARMS
    with pytest.raises(KeyError, match="valid"):
        arm_config("nope")


def test_summary_final_best_and_coverage_outside_the_band():
    s = summary(curve([7.0, 12.0, 13.0, 3.0, 12.5], [0.9, 0.5, 0.45, 0.2, 0.5]), 0.4, 0.8)
    assert (s["steps"], s["final_psnr"], s["best_psnr"], s["best_step"]) == (200, 12.5, 13.0, 100)
    assert s["min_late_psnr"] == 3.0 and s["cov_out_of_range"] == "1/4"  # evaluations from step 50 on
    table = markdown_table([("a", "x=1", s)])
    assert table.count("\n") == 3 and "| a | x=1 | 200 | 12.50 |" in table


def test_plot_and_report_write_a_png_and_fill_the_markdown(tmp_path):
    root = tmp_path / "study"
    for arm, ps in (("rms", [7.0, 12.0, 13.0]), ("default", [7.0, 12.5, 13.1])):
        (root / arm).mkdir(parents=True)
        rows = curve(ps, [0.9, 0.45, 0.42])
        if arm == "default":
            rows = [r | {"raw_psnr": r["psnr"] - 0.5} for r in rows]
        (root / arm / "curve.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (root / "baselines.json").write_text(json.dumps({"raw": {"psnr": 10.4}, "orb_ransac": {"psnr": 12.5}}))
    md = tmp_path / "study.md"
    md.write_text("intro\n<!-- study-table -->\nold\n<!-- /study-table -->\nrest\n")
    png = tmp_path / "img" / "s.png"
    table = report(root, ["sim-small-old", "rms", "default"], md, png)  # an arm without a curve is left out
    text = md.read_text()
    assert text.startswith("intro\n") and text.endswith("rest\n") and "old" not in text and table in text
    assert "| rms |" in table and "sim-small-old" not in table
    for path in (png, png.with_name("s_default.png")):
        img = cv2.imread(str(path))
        assert img is not None and img.shape[1] == 900
    plot({"only": curve([5.0], [0.5])}, tmp_path / "one.png")  # a single point draws no line, still a PNG
    assert cv2.imread(str(tmp_path / "one.png")) is not None
