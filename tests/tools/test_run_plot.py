"""The run plot's heading panel (`auvemu mission --plot`): truth and estimate on one convention,
and the estimate's error on its own axis, on a real run whose heading crosses 180°."""

from __future__ import annotations

import numpy as np
import pytest

from bridge.files import config
from bridge.harness.runner import run_mission
from bridge.tools.report import _pyplot, estimate_like_truth, plot_run, run_figure


@pytest.fixture(scope="module")
def past_180():
    """From 170° to 200° on the vehicle's realistic sensors: the true heading runs on to 200°, the
    firmware's estimate wraps to −160°."""
    cfg = config.load(overrides={"plant.model": "linear", "initial.heading_deg": 170,
                                 "items": [{"heading": {"heading_deg": 200, "hold_s": 40}}]})
    run = run_mission(cfg)
    cols = run.columns
    assert np.nanmax(cols["heading_deg"]) > 195 and np.nanmin(cols["est_heading_deg"]) < -150  # the case
    return cols


def test_the_estimate_is_drawn_on_the_truths_convention(past_180):
    cols = past_180
    est = estimate_like_truth(cols["heading_deg"], cols["est_heading_deg"])
    ok = np.isfinite(cols["est_heading_deg"])
    assert np.isnan(est[~ok]).all()  # no estimate yet: nothing drawn
    assert np.max(np.abs(est[ok] - cols["heading_deg"][ok])) < 5.0  # within the filter's error, no 360° jump
    # only whole turns are added: the same angle as the firmware's
    turns = (est[ok] - cols["est_heading_deg"][ok]) / 360.0
    assert np.allclose(turns, np.round(turns), atol=1e-9) and np.any(np.round(turns) == 1)


def test_the_heading_panel_holds_no_inset_and_the_error_has_its_axis(past_180):
    plt = _pyplot()
    fig = run_figure(plt, past_180, "t")
    try:
        axes = {a.get_ylabel(): a for a in fig.axes}
        heading = axes["heading [°]"]
        assert heading.child_axes == []  # nothing drawn over the data
        drawn = {line.get_label(): line.get_ydata() for line in heading.get_lines()}
        truth, est = np.asarray(drawn["heading ψ (truth)"]), np.asarray(drawn["estimate ψ̂"])
        ok = np.isfinite(est)
        assert np.max(np.abs(est[ok] - truth[ok])) < 5.0
        err = np.asarray(axes["estimate − truth [°]"].get_lines()[0].get_ydata())
        assert np.nanmax(np.abs(err)) < 5.0 and np.nanmax(np.abs(err)) > 0.0
    finally:
        plt.close(fig)


def test_the_plot_is_written(past_180, tmp_path):
    png = tmp_path / "run.png"
    plot_run(png, past_180, "past 180°")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
