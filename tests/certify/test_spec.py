"""Margin spec: defaults, TOML loading and rejection of typos, the spec check, the torque peak."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from toolkit.certify.spec import MarginSpec, load_margin_spec, spec_violations, step_peak_torque
from toolkit.errors import ToolkitInputError
from toolkit.margins import TransferFunctionLoops, margins
from toolkit.plants import JointPlant, PlantFamily

ROOT = Path(__file__).resolve().parents[2]


def test_defaults_and_repo_config_agree():
    spec = load_margin_spec(ROOT / "configs" / "margins.toml")
    assert spec == MarginSpec()
    assert spec.min_gain_margin_db == 6.0 and spec.min_phase_margin_deg == 45.0
    assert spec.max_ms == 2.0 and spec.torque_limit is None


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[spec]\nmax_mss = 2.0\n", "max_mss"),
        ("[spec]\nmax_ms = 'two'\n", "max_ms"),
        ("[spec]\nmax_ms = nan\n", "max_ms"),
        ("[spec]\nmin_phase_margin_deg = inf\n", "min_phase_margin_deg"),
        ("[spec]\nmax_ms = true\n", "max_ms"),
        ("[other]\nmax_ms = 2.0\n", "other"),
        ("[spec\nmax_ms = 2.0\n", "invalid TOML"),
    ],
)
def test_toml_typos_rejected(tmp_path, text, needle):
    p = tmp_path / "m.toml"
    p.write_text(text)
    with pytest.raises(ToolkitInputError, match=needle):
        load_margin_spec(p)


def test_missing_file_rejected(tmp_path):
    with pytest.raises(ToolkitInputError, match="not found"):
        load_margin_spec(tmp_path / "nope.toml")


def test_spec_violations_names_constraints():
    m = margins(TransferFunctionLoops([[1.0]], [[1.0, 0.0]]))[None]  # L = 1/s
    spec = MarginSpec(min_bandwidth_rad_s=0.5)
    ok = spec_violations(m, np.array([[1.0, 0.0, 0.0]]), spec, 2.7)
    assert ok.passed.all()
    bad = spec_violations(m, np.array([[100.0, 0.0, 0.0]]), spec, 2.7)  # 100 * 0.1 > 2.7
    assert bad.failing((0, 0)) == ["torque"]


def test_peak_torque_first_sample_and_integral():
    fam = PlantFamily("g", (JointPlant("g", "j", "op", 1e-3, 0.0, 2e-3, 0.0, 1e-3),), 1e-3)
    g = np.array([[3.0, 0.0, 0.3], [3.0, 20.0, 0.3]])
    peak = step_peak_torque(g, fam, 0.1)
    assert peak[0, 0] == pytest.approx(0.3)
    assert peak[1, 0] >= (3.0 + 20.0 * 1e-3) * 0.1 - 1e-12
