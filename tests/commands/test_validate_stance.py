"""``sacpid validate --stance`` and ``--substep-table``: their files, and their refusals.

The runs are the smallest the command allows (one group, one payload or two sub-step counts,
the cheapest onsets); the measured values themselves are checked in tests/sim/.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--stance", "--payload", "3"], "payloads"),
        (["--stance", "--payload", "-0.25"], "payloads"),
        (["--payload", "0.25"], "--payload needs --stance"),
        (["--plot", "{tmp}/x.png"], "--plot needs --stance"),
        (["--stance", "--substeps", "1", "2"], "one --substeps"),
        (["--stance", "--substeps", "0"], "--substeps"),
        (["--substep-table", "--substeps", "99"], "--substeps"),
        (["--stance", "--substep-table"], "not allowed with"),
        (["--stance", "--leg", "FR"], "swing-leg validation only"),
        (["--stance", "--group", "XYZ"], "XYZ"),
        (["--substep-table", "--group", "XYZ"], "XYZ"),
        (["--stance", "--plot", "{tmp}/afile/x.png"], "is not a folder"),
        (["--stance", "--onset", "kp_mid"], "invalid choice"),
        (["--onset", "kd_high"], "--onset needs --stance"),
    ],
)
def test_bad_options_exit_2_in_one_line(argv, fragment, tmp_path: Path, run_cli) -> None:
    (tmp_path / "afile").write_text("a file\n")
    argv = [a.format(tmp=tmp_path) for a in argv]
    status, _, err = run_cli(["validate", *argv, "--out", str(tmp_path / "v.json")])
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1, err
    assert "Traceback" not in err and fragment.lower() in lines[0].lower(), lines[0]
    assert not (tmp_path / "v.json").exists()


def test_stance_writes_json_and_plot_with_provenance(tmp_path: Path, run_cli) -> None:
    # The cheapest onset: kd_high of KFE (0.4 s runs), no payload.
    out, plot = tmp_path / "s.json", tmp_path / "s.png"
    status, printed, _ = run_cli(["validate", "--stance", "--group", "KFE", "--payload", "0",
                               "--onset", "kd_high", "--out", str(out), "--plot", str(plot),
                               "--json"])  # fmt: skip
    assert status == 0
    doc = json.loads(out.read_text())
    prov = doc["provenance"]
    assert {"command", "config", "seed", "toolkit_version", "pybullet_api_version", "date"} <= set(
        prov
    )
    assert prov["config"]["payloads"] == [0.0] and prov["config"]["groups"] == ["KFE"]
    rows = doc["rows"]
    assert [r["onset"] for r in rows] == ["kd_high"] and prov["config"]["onsets"] == ["kd_high"]
    for r in rows:
        assert r["group"] == "KFE" and r["payload"] == 0.0 and r["substeps"] == 1
        assert math.isfinite(r["predicted"]) and isinstance(r["within_target"], bool)
    assert json.loads(printed)["out"] == str(out)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from PIL import Image

    assert "sacpid validate --stance" in Image.open(plot).text["Description"]
