"""The CLI's outputs on a fixed reference set stay what they were (tests/data/reference).

These are deterministic runs: the margins and plants of Solo12 and two short PyBullet trots.
Every number must match to :data:`RELATIVE` (another build of the dependencies, no more),
every string and flag exactly, so a refactoring that changes a result fails here.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import shlex
from pathlib import Path

import pytest

from toolkit.cli import main

REFERENCE = Path(__file__).resolve().parent / "data" / "reference"

#: Relative tolerance of every number. The files were written with an earlier build of
#: Pinocchio; pin 4.1 moves the plants' last bits, and the near-marginal Solo12 loop of
#: ``margins_robot.json`` (gain margin -0.06 dB, Ms 141) and 2 s of contact dynamics amplify
#: that (measured: 3e-8 relative on the margins and powers, 4e-6 on the small roll/pitch
#: variance of ``simulate_hand.json``). 1e-9 failed a fresh install.
RELATIVE = 1e-5

#: file -> command line (without ``sacpid``), as listed in tests/data/reference/README.md.
COMMANDS = {
    "linearize.json": "linearize --robot solo12 --json",
    "margins_robot.json": "margins --robot solo12 --kp 3 --kd 0.3 --json",
    "margins_kfe.json": "margins --robot solo12 --kp 3 --ki 1 --kd 0.3 --group KFE --json",
    "margins_tf.json": "margins --num 1 --den 1 2 1 0 --kp 1 --json",
    "simulate_nominal.json": "simulate --robot solo12 --gains nominal --seconds 2 --seed 0 --json",
    "simulate_hand.json": (
        "simulate --robot solo12 --gains hand --terrain rough:2 --seconds 2 --seed 3 --json"
    ),
}


def _mismatches(ref: object, got: object, path: str = "$") -> list[str]:
    """Where two JSON documents differ (numbers compared to :data:`RELATIVE`)."""
    if isinstance(ref, dict) and isinstance(got, dict):
        if set(ref) != set(got):
            return [f"{path}: keys {sorted(set(ref) ^ set(got))} differ"]
        return [m for k in ref for m in _mismatches(ref[k], got[k], f"{path}.{k}")]
    if isinstance(ref, list) and isinstance(got, list):
        if len(ref) != len(got):
            return [f"{path}: length {len(got)} != {len(ref)}"]
        return [m for i, (a, b) in enumerate(zip(ref, got, strict=True)) for m in
                _mismatches(a, b, f"{path}[{i}]")]  # fmt: skip
    numeric = (int, float)
    if isinstance(ref, numeric) and isinstance(got, numeric) and not isinstance(ref, bool):
        if isinstance(got, bool) or not math.isclose(ref, got, rel_tol=RELATIVE, abs_tol=1e-12):
            return [f"{path}: {got!r} != {ref!r}"]
        return []
    return [] if ref == got else [f"{path}: {got!r} != {ref!r}"]


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_reference_output(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(REFERENCE.parents[2])  # the repository root: data/gainsets is found
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        status = main(shlex.split(COMMANDS[name]))
    assert status == 0
    got = json.loads(out.getvalue())
    ref = json.loads((REFERENCE / name).read_text())
    bad = _mismatches(ref, got)
    assert not bad, f"{name}: {len(bad)} values differ, first: {bad[:5]}"


def test_mismatch_finder_sees_a_change() -> None:
    """The comparison itself: a relative change of 1e-4 or a flipped flag is reported, a
    difference between builds (4e-6) is not."""
    ref = {"rows": [{"ms": 1.5, "stable": True, "joint": "FL_KFE"}]}
    assert _mismatches(ref, json.loads(json.dumps(ref))) == []
    assert _mismatches(ref, {"rows": [{"ms": 1.5 * (1 + 1e-4), "stable": True, "joint": "FL_KFE"}]})
    assert not _mismatches(
        ref, {"rows": [{"ms": 1.5 * (1 + 4e-6), "stable": True, "joint": "FL_KFE"}]}
    )
    assert _mismatches(ref, {"rows": [{"ms": 1.5, "stable": False, "joint": "FL_KFE"}]})
    assert _mismatches(ref, {"rows": []})
