"""`light3dpose eval`: fixed seeded benchmarks per number of views, tables, plot and JSON."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from light3dpose_ros.cli import main
from light3dpose_ros.eval.views import panoptic_frames
from light3dpose_ros.synth.rigs import data_dir

pytestmark = pytest.mark.slow


def test_eval_prints_tables_and_writes_plot_and_json(tmp_path, capsys) -> None:
    plot, js = tmp_path / "views.png", tmp_path / "eval.json"
    args = [
        "eval",
        "--model",
        "identity",
        "--samples",
        "2",
        "--panoptic-frames",
        "1",
        "--views",
        "1",
        "3",
        "--plot",
        str(plot),
        "--json",
        str(js),
        "--precision",
        "fp32",
    ]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "| views | MPJPE (cm) | PCP (%)" in out and "synthetic (2 scenes" in out
    img = cv2.imread(str(plot))
    assert img is not None and img.shape[1] == 900
    res = json.loads(js.read_text())["results"]
    syn = res["synthetic"]
    assert set(syn) == {"1", "3"}
    assert syn["3"]["n_gt"] == 1 + 2  # scenes of 1 and 2 people
    assert 0.0 <= syn["3"]["pcp"] <= 1.0
    assert syn["3"]["oracle"]["n_gt"] == 3 and "persons" not in syn["3"]["oracle"]
    assert "oracle PCP (%)" in out
    if (data_dir() / "panoptic_band_gt").is_dir():
        assert res["panoptic_band_gt"]["3"]["n_gt"] == 3
    # Same seed, same numbers.
    assert main([*args, "--no-panoptic", "--views", "3", "--plot", ""]) == 0
    again = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("| 3 |"))
    assert row in again


def test_panoptic_gt_frames_are_real_poses_in_world_metres() -> None:
    if not (data_dir() / "panoptic_band_gt").is_dir():
        return
    frames = panoptic_frames(data_dir(), 4)
    assert len(frames) == 4
    for _, _, gt in frames:
        assert gt.shape == (3, 14, 3)
        neck_z = gt[:, 0, 2]
        assert np.all((neck_z > 0.8) & (neck_z < 1.8))  # z up, metres (band members sit/stand)


def test_refinement_on_the_2d_heatmaps_lowers_the_shipped_models_error(tmp_path) -> None:
    """The same scenes with and without decode/refine.py: the refined joints are closer."""
    results = {}
    for flag in ([], ["--no-refine"]):
        js = tmp_path / f"eval{len(flag)}.json"
        args = [
            "eval",
            "--samples",
            "3",
            "--views",
            "4",
            "--no-panoptic",
            "--plot",
            "",
            "--json",
            str(js),
            "--precision",
            "fp32",
            *flag,
        ]
        assert main(args) == 0
        res = json.loads(js.read_text())
        assert res["refine"] is (not flag)
        results[bool(flag)] = res["results"]["synthetic"]["4"]
    assert results[False]["mpjpe"] < 0.8 * results[True]["mpjpe"], results


def test_the_oracle_triangulates_the_renderers_keypoints() -> None:
    """Clean maps: the oracle is exact wherever two views report a joint; with noise it has the
    error of the jitter and it loses the joints that fewer than two views report."""
    from light3dpose_ros.eval.metrics import evaluate
    from light3dpose_ros.eval.views import oracle_sample
    from light3dpose_ros.synth.poses import sample_scene
    from light3dpose_ros.synth.render import CLEAN, NoiseConfig
    from light3dpose_ros.synth.rigs import random_rig
    from light3dpose_ros.synth.scenes import render_sample

    rng = np.random.default_rng(3)
    people = sample_scene(rng, 4, (0.0, 0.0), (1.8, 1.8))
    rig = random_rig(rng, 6, (0.0, 0.0))
    clean = oracle_sample(render_sample(rng, people, rig, CLEAN), range(6))
    ok = np.isfinite(clean).all(-1)
    assert ok.mean() > 0.9
    assert np.abs(clean[ok] - people[ok]).max() < 1e-5  # 10 um: iterative undistortion + SVD
    noisy = render_sample(rng, people, rig, NoiseConfig())
    r6 = evaluate([oracle_sample(noisy, range(6))], [people])
    r2 = evaluate([oracle_sample(noisy, range(2))], [people])
    assert 0.005 < r6["mpjpe"] < 0.06
    assert r2["missing_joints"] > r6["missing_joints"]
