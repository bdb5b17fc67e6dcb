"""The benchmark figures: drawn from the results they are given, written as whole PNG files."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from matplotlib.figure import Figure

from light3dpose_ros.cli import main
from light3dpose_ros.config import TrackerConfig
from light3dpose_ros.eval.plots import save_png, tracking_figure, views_figure, write_views_plot
from light3dpose_ros.eval.tracking.benchmark import evaluate, tracking_panels, write_plot
from light3dpose_ros.eval.tracking.scenes import SPACE_HALF

NAN = math.nan
CURVES = {
    "synthetic": {
        1: {"pcp": 0.25, "mpjpe": 0.20},
        3: {"pcp": 0.75, "mpjpe": 0.10},
        10: {"pcp": 1.0, "mpjpe": 0.03},
    },
    "synthetic oracle": {
        1: {"pcp": 0.0, "mpjpe": NAN},
        3: {"pcp": 0.7, "mpjpe": 0.05},
        10: {"pcp": 1.0, "mpjpe": 0.02},
    },
}


def test_views_figure_plots_the_given_numbers() -> None:
    fig = views_figure(CURVES)
    pcp, mpjpe = fig.axes[:2]
    assert [line.get_label() for line in pcp.lines] == list(CURVES)
    np.testing.assert_allclose(np.asarray(pcp.lines[0].get_ydata(), float), [25, 75, 100])
    np.testing.assert_allclose(np.asarray(mpjpe.lines[0].get_ydata(), float), [20, 10, 3])
    # NaN (nobody matched at 1 view) is left out: the oracle's MPJPE starts at 3 views
    np.testing.assert_allclose(np.asarray(mpjpe.lines[1].get_xdata(), float), [1, 2])
    np.testing.assert_allclose(np.asarray(mpjpe.lines[1].get_ydata(), float), [5, 2])
    assert [t.get_text() for t in pcp.get_xticklabels()] == ["1", "3", "10"]
    assert pcp.lines[1].get_linestyle() == "--" and pcp.lines[0].get_linestyle() == "-"


def test_views_plot_is_a_whole_png(tmp_path) -> None:
    path = write_views_plot(tmp_path / "sub" / "views.png", CURVES)
    img = cv2.imread(str(path))
    assert img is not None and img.shape == (380, 900, 3)
    assert (img < 128).any()  # something was drawn
    assert [p.name for p in path.parent.iterdir()] == ["views.png"]  # no temporary file left


def test_failed_write_keeps_the_old_file(tmp_path) -> None:
    path = tmp_path / "views.png"
    path.write_bytes(b"old")
    fig = Figure()
    fig.text(0.5, 0.5, r"$\frac$")  # mathtext that cannot render
    with pytest.raises(ValueError):
        save_png(fig, path)
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["views.png"]


def test_tracking_figure_draws_the_benchmark_results(tmp_path) -> None:
    reports = evaluate(TrackerConfig(), select=lambda sc: sc.name == "walk")
    (panel,) = tracking_panels(reports)
    rep = reports[0]
    assert panel.title == f"walk: IDSW {rep.mot.idsw}"
    ids = {h.id for hyps in rep.outputs for h in hyps}
    assert set(panel.necks) == ids
    assert sum(len(xy) for xy in panel.necks.values()) == sum(len(h) for h in rep.outputs)
    neck = panel.errors["neck"]
    assert neck is not None and neck.track_id in ids
    assert len(neck.raw) == len(neck.smoothed) == 60
    assert np.nanstd(neck.smoothed) < np.nanstd(neck.raw)  # smoothing shows in the trace
    fig = tracking_figure([panel], SPACE_HALF)
    top = fig.axes[0]
    for p, line in enumerate(top.lines):
        np.testing.assert_allclose(np.asarray(line.get_xydata(), float), rep.seq.gt[:, p, 0, :2])
    np.testing.assert_allclose(np.asarray(fig.axes[1].lines[-1].get_ydata(), float), 100 * neck.smoothed)
    img = cv2.imread(str(write_plot(reports, tmp_path / "tracking.png")))
    assert img is not None and img.shape == (1000, 310, 3)


def test_eval_replot_redraws_from_saved_json(tmp_path, capsys) -> None:
    results = {name: {str(v): dict(r, oracle=r) for v, r in c.items()} for name, c in CURVES.items()}
    js, png = tmp_path / "eval.json", tmp_path / "views.png"
    js.write_text(json.dumps({"model": "x", "results": results}))
    assert main(["eval", "--replot", str(js), "--plot", str(png)]) == 0
    img = cv2.imread(str(png))
    assert img is not None and img.shape == (380, 900, 3)
    js.write_text(json.dumps({"results": {"synthetic": {"1": {"pcp": "high"}}}}))
    assert main(["eval", "--replot", str(js), "--plot", str(png)]) == 2
    err = capsys.readouterr().err
    assert str(js) in err and "light3dpose eval --json" in err
