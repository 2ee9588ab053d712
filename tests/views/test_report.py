"""Plots (compute/draw) and the self-contained HTML report."""

from __future__ import annotations

import argparse
import json
import re
from dataclasses import dataclass, field

import matplotlib
import numpy as np
import pytest
from matplotlib.patches import Circle, Rectangle

from toolkit.commands.report import register
from toolkit.errors import ToolkitInputError
from toolkit.pid import PIDConfig
from toolkit.plants import LinearizationConfig, linearize
from toolkit.robots import load_robot
from toolkit.views import plots
from toolkit.views.report import SECTION_KINDS, write_report

matplotlib.use("Agg")

GAINS = np.array([3.0, 0.0, 0.3])


@pytest.fixture(scope="module")
def robot():
    return load_robot("solo12")


@pytest.fixture(scope="module")
def families(robot):
    return linearize(robot, LinearizationConfig(gait_samples=1, payload_fractions=()))


@pytest.fixture(scope="module")
def kfe(families):
    return families["KFE"]


@dataclass(frozen=True)
class StandInGainSet:
    """Minimal duck-typed gain set (the attributes the report reads)."""

    robot: str = "solo12"
    groups: tuple[str, ...] = ("HAA", "HFE", "KFE")
    bounds: dict = field(
        default_factory=lambda: {
            g: (np.array([2.5, 0.0, 0.2]), np.array([4.0, 0.5, 0.4])) for g in ("HAA", "HFE", "KFE")
        }
    )
    nominal: dict = field(
        default_factory=lambda: {g: np.array([3.2, 0.1, 0.3]) for g in ("HAA", "HFE", "KFE")}
    )
    hand_tuned: dict = field(
        default_factory=lambda: {g: np.array([3.0, 0.0, 0.3]) for g in ("HAA", "HFE", "KFE")}
    )


# ----------------------------------------------------------------------------- responses


def test_bode_magnitude_is_one_at_crossover(kfe):
    b = plots.bode_response(GAINS, kfe)
    assert b.magnitude_db.shape == b.phase_deg.shape == (len(kfe), b.omega.size)
    wc = np.asarray(b.margins.gain_crossover_rad_s)
    checked = 0
    for i in np.flatnonzero(np.isfinite(wc)):
        mag = np.interp(np.log(wc[i]), np.log(b.omega), b.magnitude_db[i])
        assert abs(mag) < 0.3
        # the -180 line reads the phase margin
        ph = np.interp(np.log(wc[i]), np.log(b.omega), b.phase_deg[i])
        assert ph + 180 == pytest.approx(float(b.margins.phase_margin_deg[i]), abs=1.5)
        checked += 1
    assert checked
    assert 1 <= len(b.highlight) <= 3


def test_nyquist_circle_radius_is_inverse_ms(kfe):
    n = plots.nyquist_response(GAINS, kfe)
    assert n.circle_radius == pytest.approx(1.0 / n.ms)
    # no loop enters the Ms circle (grid resolution aside)
    dist = np.abs(n.response + 1.0).min()
    assert dist >= n.circle_radius * 0.98


def test_sensitivity_peak_matches_ms(kfe):
    s = plots.sensitivity_response(GAINS, kfe)
    m = plots.family_loop_margins(GAINS[None, :], kfe)[0]
    assert 10 ** (s.s_db.max() / 20) == pytest.approx(float(np.max(m.ms)), rel=0.02)
    # S + T = 1
    lin_s, lin_t = 10 ** (s.s_db / 20), 10 ** (s.t_db / 20)
    assert np.all(lin_t <= lin_s + 1 + 1e-9)


def test_step_response_settles_near_reference(kfe):
    st = plots.step_response(GAINS, kfe, amplitude=0.1, duration=0.4)
    assert st.angle.shape == st.torque.shape == (len(st.labels), st.time.size)
    assert st.stable.all()
    # torque right after the delay is Kp * r (derivative on measurement: no kick)
    assert st.torque[0, 1] == pytest.approx(GAINS[0] * 0.1, rel=1e-6)
    assert np.all(np.abs(st.angle[:, -1] - 0.1) < 0.05)


def test_margin_map_shapes_and_gridding(kfe):
    mm = plots.margin_map_response(kfe, 0.0, (0.0, 8.0), (0.0, 0.8), n=5)
    assert mm.gain_margin_db.shape == mm.phase_margin_deg.shape == mm.stable.shape == (5, 5)
    assert mm.kp.tolist() == pytest.approx([0.8, 2.4, 4.0, 5.6, 7.2])
    with pytest.raises(ToolkitInputError):
        plots.margin_map_response(kfe, 0.0, (1.0, 1.0), (0.0, 1.0), n=5)


@pytest.mark.parametrize("bad", [[-1.0, 0.0, 0.3], [np.nan, 0.0, 0.3], [1.0, 2.0]])
def test_bad_gains_rejected(kfe, bad):
    with pytest.raises(ToolkitInputError):
        plots.bode_response(bad, kfe)


# ----------------------------------------------------------------------------- plots


def test_plots_have_expected_artists(kfe):
    fig = plots.bode_plot(plots.bode_response(GAINS, kfe))
    mag, ph = fig.axes[:2]
    assert len(mag.lines) >= len(kfe) and mag.get_xscale() == "log"
    assert any(np.allclose(line.get_ydata(), -180) for line in ph.lines)
    assert "dB" in mag.get_ylabel() and "rad/s" in ph.get_xlabel()

    n = plots.nyquist_response(GAINS, kfe)
    ax = plots.nyquist_plot(n).axes[0]
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    ms_circle = [c for c in circles if tuple(c.center) == (-1, 0) and c.fill]
    assert ms_circle and ms_circle[0].radius == pytest.approx(n.circle_radius)
    assert any(c.radius == 1.0 and tuple(c.center) == (0, 0) for c in circles)

    fig = plots.sensitivity_plot(plots.sensitivity_response(GAINS, kfe))
    assert all(a.get_xscale() == "log" for a in fig.axes[:2])

    fig = plots.step_plot(plots.step_response(GAINS, kfe, duration=0.1))
    assert fig.axes[0].get_legend() is not None

    box = (np.array([2.0, 0.0, 0.2]), np.array([4.0, 0.0, 0.4]))
    mm = plots.margin_map_response(
        kfe, 0.0, (0, 8), (0, 0.8), n=4, box=box, nominal=GAINS, hand_tuned=GAINS
    )
    fig = plots.margin_map_plot(mm)
    rects = [p for p in fig.axes[0].patches if isinstance(p, Rectangle) and not p.get_fill()]
    assert rects and rects[0].get_xy() == (2.0, 0.2)
    assert rects[0].get_width() == pytest.approx(2.0)


# ----------------------------------------------------------------------------- report


def _check_html(text: str, groups) -> None:
    for g in groups:
        assert f'id="{g}"' in text
        for kind in SECTION_KINDS:
            assert f'id="{g}-{kind}"' in text
    assert text.count("data:image/png;base64,") == 5 * len(groups)
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", text)
    assert "http://" not in text and "https://" not in text
    for key in ("toolkit version", "plant hash", "command", "date"):
        assert key in text


def test_report_contains_every_section(tmp_path, robot, families):
    out = tmp_path / "deep" / "dir" / "solo12.html"
    gains = {g: GAINS for g in families}
    res = write_report(robot, families, gains, out, command="sacpid report", map_points=4)
    text = out.read_text()
    _check_html(text, list(families))
    assert families.hash() in text
    assert res.sections == tuple(f"{g}-{k}" for g in families for k in SECTION_KINDS)
    assert [p.name for p in out.parent.iterdir()] == ["solo12.html"]  # no temp file left


def test_report_with_gain_set_draws_box(tmp_path, robot, families):
    out = tmp_path / "gs.html"
    res = write_report(robot, families, StandInGainSet(), out, groups=["KFE"], map_points=4)
    text = out.read_text()
    _check_html(text, ["KFE"])
    assert "certified box Kp 2.5..4" in text
    assert len(res.sections) == len(SECTION_KINDS)


def test_report_rejects_bad_input(tmp_path, robot, families):
    out = tmp_path / "bad.html"
    with pytest.raises(ToolkitInputError):
        write_report(robot, families, {"KFE": [-1, 0, 0.3]}, out, groups=["KFE"])
    with pytest.raises(ToolkitInputError):
        write_report(robot, families, {"KFE": GAINS}, out)  # HAA missing
    with pytest.raises(ToolkitInputError):
        write_report("go1", families, StandInGainSet(), out)
    assert not out.exists()


def test_atomic_write_leaves_old_file_on_failure(tmp_path, robot, families, monkeypatch):
    out = tmp_path / "r.html"
    out.write_text("old")
    monkeypatch.setattr("toolkit.views.report._png_uri", lambda fig: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        write_report(robot, families, {"KFE": GAINS}, out, groups=["KFE"], map_points=2)
    assert out.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["r.html"]


# ----------------------------------------------------------------------------- command


def _parse(argv):
    p = argparse.ArgumentParser()
    sub = p.add_subparsers()
    register(sub)
    return p.parse_args(argv)


def test_command_json(tmp_path, capsys, monkeypatch, families):
    monkeypatch.setattr("toolkit.plants.linearize", lambda robot: families)
    out = tmp_path / "reports" / "solo12.html"
    args = _parse(
        ["report", "--group", "KFE", "--kp", "4", "--map-points", "3", "--out", str(out), "--json"]
    )
    assert args.handler(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["out"] == str(out)
    assert doc["sections"] == [f"KFE-{k}" for k in SECTION_KINDS]
    assert "Kp 4 N m/rad, Ki 0 N m/(rad s), Kd 0.3" in out.read_text()


@pytest.mark.parametrize("flag,value", [("--kp", "-1"), ("--kd", "nan"), ("--ki", "inf")])
def test_command_rejects_bad_gains(tmp_path, flag, value):
    out = tmp_path / "x.html"
    args = _parse(["report", flag, value, "--out", str(out)])
    with pytest.raises(ToolkitInputError):
        args.handler(args)
    assert not out.exists()


def test_pid_config_passthrough(kfe):
    cfg = PIDConfig(dt=kfe.dt, derivative_cutoff_hz=100.0, delay_samples=2)
    a = plots.family_loop_margins(GAINS[None, :], kfe, cfg)
    b = plots.family_loop_margins(GAINS[None, :], kfe)
    assert float(a.phase_margin_deg.min()) < float(b.phase_margin_deg.min())
