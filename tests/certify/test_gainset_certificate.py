"""The gain-set file carries its proof: schema 2, re-verified on load, tampering refused."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from toolkit.certify.falsify import sequence_growth
from toolkit.certify.gainset import GainSet, load_gain_set, save_gain_set
from toolkit.certify.proof import certificate_from_dict, switching_gain_set
from toolkit.certify.switching import joint_closed_loops
from toolkit.cli import main
from toolkit.errors import ToolkitInputError
from toolkit.pid import PIDConfig
from toolkit.plants import JointPlant, PlantFamily

CFG = PIDConfig(dt=0.001)
#: Solo12-like KFE plants: two stance (open-loop unstable, heavy) and two swing (light).
FAMILY = PlantFamily(
    "KFE",
    (
        JointPlant("KFE", "FL_KFE", "stance", 0.0073, -2.0, 2e-3, 3.6e-4, 0.001, True),
        JointPlant("KFE", "FL_KFE", "stance+50%", 0.0092, -0.65, 2e-3, 3.6e-4, 0.001, True),
        JointPlant("KFE", "FL_KFE", "swing", 0.00077, 0.020, 2e-3, 3.6e-4, 0.001),
        JointPlant("KFE", "FL_KFE", "swing_locked", 0.00091, 0.030, 2e-3, 3.6e-4, 0.001),
    ),
    0.001,
)
NOMINAL = (4.6, 13.0, 0.22)
#: The margin box handed to the switching step: the certificate holds in all of it (Ki floored).
BOX = ((4.5, 10.0, 0.215), (4.7, 14.0, 0.225))
SHIPPED = "data/gainsets/solo12_scheduled_switching.json"


def _margin_set() -> GainSet:
    return GainSet(robot="solo12", groups=("KFE",), bounds={"KFE": BOX},
                   nominal={"KFE": NOMINAL}, hand_tuned={})  # fmt: skip


@pytest.fixture(scope="module")
def certified_doc() -> dict:
    gs = switching_gain_set(_margin_set(), {"KFE": FAMILY}, steps=1, bisection_steps=2, sweeps=0)
    assert gs.switching_certified
    return gs.to_dict()


def _write(tmp_path: Path, doc: dict, name: str = "gs.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def _load(path: Path, **kw) -> GainSet:
    return load_gain_set(path, check_plants=False, verify=False, **kw)


def test_a_file_with_a_valid_certificate_loads(certified_doc, tmp_path):
    assert certified_doc["schema_version"] == 2
    cert = certified_doc["switching_certificate"]["KFE"]
    # Ki floored at 20% of the upper Ki (2.8 < nominal 13: no lowering), full box certified.
    assert cert["boxes"]["swing"] == {"lower": [4.5, 10.0, 0.215], "upper": [4.7, 14.0, 0.225]}
    assert cert["search"]["scale"] == {"stance": 1.0, "swing": 1.0}
    assert 0 < cert["falsification"]["worst_growth_per_sample"] <= cert["decay_rate_per_sample"]
    assert cert["decay_rate_per_sample"] < 1 and cert["switching"]["ki_floor"]["stance"] == 10.0
    gs = _load(_write(tmp_path, certified_doc))
    assert gs.switching_certified and gs.certified
    np.testing.assert_array_equal(gs.upper, [BOX[1]])
    back = certificate_from_dict(gs.switching["KFE"], "x")
    assert back.rho == cert["decay_rate_per_sample"] and back.config == CFG
    # Saved again, the same document (the proof survives a round trip bit for bit).
    again = save_gain_set(gs, tmp_path / "again.json")
    assert json.loads(again.read_text()) == json.loads(json.dumps(certified_doc))


def _missing_lyapunov(d):  # a plant pointing at a matrix that is not stored
    d["switching_certificate"]["KFE"]["lyapunov"]["swing"]["plant_matrix"][0] = 99


def _wrong_lyapunov(d):
    d["switching_certificate"]["KFE"]["lyapunov"]["swing"]["matrices"][0] = np.eye(6).tolist()


def _decay(d):
    d["switching_certificate"]["KFE"]["decay_rate_per_sample"] *= 0.9999


def _widened_set_box(d):
    d["bounds"]["KFE"]["upper"][0] = 4.8


def _widened_both(d):
    d["bounds"]["KFE"]["lower"][0] = 0.8
    for ph in ("stance", "swing"):
        d["switching_certificate"]["KFE"]["boxes"][ph]["lower"][0] = 0.8


def _missing(d):
    del d["switching_certificate"]


def _missing_group(d):
    d["switching_certificate"] = {}


def _falsified_above(d):
    cert = d["switching_certificate"]["KFE"]
    cert["falsification"]["worst_growth_per_sample"] = cert["decay_rate_per_sample"] * 1.001


def _law(d):
    d["switching_certificate"]["KFE"]["law"]["derivative_cutoff_hz"] = 100.0


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        (_wrong_lyapunov, "vertex inequality"),
        (_missing_lyapunov, "not stored"),
        (_decay, "decay rate"),
        (_widened_set_box, "differs from the certified"),
        (_widened_both, "vertex inequality"),
        (_missing, "claims a switching certificate"),
        (_missing_group, "group KFE has none"),
        (_falsified_above, "falsifier"),
        (_law, "toolkit's PID"),
    ],
    ids=lambda x: getattr(x, "__name__", x),
)
def test_a_tampered_proof_is_refused_in_one_line(certified_doc, tmp_path, edit, fragment):
    doc = copy.deepcopy(certified_doc)
    edit(doc)
    with pytest.raises(ToolkitInputError, match=fragment) as exc:
        _load(_write(tmp_path, doc))
    assert "\n" not in str(exc.value) and "gs.json" in str(exc.value)


def test_the_certified_flag_flipped_is_refused_unless_asked(certified_doc, tmp_path):
    doc = copy.deepcopy(certified_doc)
    doc["certified"] = False
    path = _write(tmp_path, doc)
    with pytest.raises(ToolkitInputError, match=r'"certified": false.*--uncertified') as exc:
        _load(path)
    assert "\n" not in str(exc.value)
    # Even asked, an uncertified set cannot carry a proof (the flag would skip its box check).
    with pytest.raises(ToolkitInputError, match="cannot carry a switching proof"):
        _load(path, uncertified=True)
    # A margin-only (schema 1) set flipped to uncertified: refused, then loaded when asked.
    plain = _margin_set().to_dict()
    assert plain["schema_version"] == 1 and "switching_certificate" not in plain
    plain["certified"] = False
    plain["bounds"]["KFE"]["upper"][0] = 100.0  # the tampered box the flag used to let through
    path = _write(tmp_path, plain, "plain.json")
    with pytest.raises(ToolkitInputError, match="--uncertified"):
        load_gain_set(path)
    gs = load_gain_set(path, uncertified=True)
    assert not gs.certified and gs.upper[0, 0] == 100.0


def test_schema_1_files_still_load_as_margin_certified_sets():
    for name in ("solo12.json", "solo12_scheduled.json"):
        path = Path("data/gainsets") / name
        assert json.loads(path.read_text())["schema_version"] == 1
        gs = load_gain_set(path, verify=False)  # plant hash still checked
        assert gs.certified and not gs.switching_certified and gs.switching is None
    doc = _margin_set().to_dict()
    doc["schema_version"] = 3
    with pytest.raises(ToolkitInputError, match="schema_version 3"):
        GainSet.from_dict(doc)
    doc["schema_version"] = 1
    doc["switching_certificate"] = {}
    with pytest.raises(ToolkitInputError, match="schema_version 1 has no switching"):
        GainSet.from_dict(doc)


def test_the_cli_flag_loads_an_uncertified_file(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(Path(__file__).resolve().parents[2])
    doc = json.loads(Path("data/gainsets/solo12.json").read_text())
    doc["certified"] = False
    path = _write(tmp_path, doc, "flipped.json")
    out = tmp_path / "base.json"
    argv = ["simulate", "--gainset", str(path), "--seconds", "0.05", "--baseline-seeds", "0",
            "--baseline", str(out)]  # fmt: skip
    assert main(argv) == 2
    assert "--uncertified" in capsys.readouterr().err and not out.exists()
    assert main([*argv, "--uncertified", "--json"]) == 0
    assert "UNCERTIFIED" in capsys.readouterr().err
    assert json.loads(out.read_text())["provenance"]["uncertified"] is True


def test_the_switching_step_keeps_the_nominal_gains_and_the_margin_box():
    wide = GainSet(robot="solo12", groups=("KFE",), nominal={"KFE": NOMINAL}, hand_tuned={},
                   bounds={"KFE": ((0.8, 0.0, 0.10), (5.6, 20.0, 0.24))})  # fmt: skip
    gs = switching_gain_set(wide, {"KFE": FAMILY}, steps=2, bisection_steps=1, sweeps=0)
    lo, hi = gs.bounds["KFE"]
    assert np.all(lo <= NOMINAL) and np.all(np.asarray(NOMINAL) <= hi)
    assert np.all(lo >= wide.bounds["KFE"][0]) and np.all(hi <= wide.bounds["KFE"][1])
    search = gs.switching["KFE"]["search"]
    scale = search["scale"]["swing"]
    assert 0 < scale < 1 and search["volume_fraction"]["swing"] < 1
    # The Ki floor is 20% of the upper Ki 20; the box is scaled about the nominal from there.
    assert search["ki_floor"] == {"stance": 4.0, "swing": 4.0}
    assert lo[1] == pytest.approx(13.0 + scale * (4.0 - 13.0), rel=1e-12)
    # A nominal Ki below the floor lowers the floor to it (the nominal stays in the box).
    margin_box = ((4.5, 0.0, 0.215), (4.7, 14.0, 0.225))
    low_ki = GainSet(robot="solo12", groups=("KFE",), nominal={"KFE": (4.6, 1.0, 0.22)},
                     hand_tuned={}, bounds={"KFE": margin_box})  # fmt: skip
    gs = switching_gain_set(low_ki, {"KFE": FAMILY}, steps=1, bisection_steps=1, sweeps=0)
    assert gs.bounds["KFE"][0][1] == 1.0 and gs.switching["KFE"]["search"]["notes"]
    zero = GainSet(robot="solo12", groups=("KFE",), nominal={"KFE": (4.6, 0.0, 0.22)},
                   hand_tuned={}, bounds={"KFE": margin_box})  # fmt: skip
    with pytest.raises(ToolkitInputError, match="nominal Ki is 0"):
        switching_gain_set(zero, {"KFE": FAMILY}, steps=1, bisection_steps=1, sweeps=0)


#: The issue's destabilising sequences: KFE swing vertices (rounded), 160 then 100 samples.
KFE_A, KFE_B = (0.805, 0.554, 0.106), (0.805, 55.35, 0.233)
HFE_STANCE, HFE_SWING = (7.602, 0.051, 0.626), (2.298, 198.8, 0.441)


@pytest.fixture(scope="module")
def shipped():
    if not Path(SHIPPED).exists():
        pytest.skip(f"{SHIPPED} not written yet (sacpid certify --scheduled --switching)")
    return load_gain_set(SHIPPED, verify=False)  # the proof and the plants re-checked


def test_the_shipped_switching_set_re_verifies_and_excludes_the_issue_sequences(shipped):
    from toolkit.plants import linearize
    from toolkit.robots import load_robot

    gs = shipped
    assert gs.switching_certified and gs.scheduled
    # Both KFE swing vertices of the growing sequence lie outside the certified swing box.
    lo, hi = gs.schedule["swing"]["KFE"]
    for v in (KFE_A, KFE_B):
        assert np.any(np.asarray(v) < lo - 1e-9) or np.any(np.asarray(v) > hi + 1e-9), v
    lo_st, hi_st = gs.schedule["stance"]["HFE"]
    lo_sw, hi_sw = gs.schedule["swing"]["HFE"]
    assert np.any(np.asarray(HFE_STANCE) < lo_st) or np.any(np.asarray(HFE_STANCE) > hi_st)
    assert np.any(np.asarray(HFE_SWING) < lo_sw) or np.any(np.asarray(HFE_SWING) > hi_sw)
    # The sequence still grows (so excluding it matters), and the certificate beats every
    # falsified sequence in the new boxes.
    fam = linearize(load_robot("solo12"))["KFE"]
    plant = fam.plants[fam.labels.index("FL_KFE@swing_locked")]
    a, b = joint_closed_loops(plant.inertia, plant.damping, plant.stiffness, [KFE_A, KFE_B], CFG)
    assert sequence_growth([(a, 160), (b, 100)]) > 1.003
    for g in gs.groups:
        cert = gs.switching[g]
        assert cert["falsification"]["worst_growth_per_sample"] <= cert["decay_rate_per_sample"]
        assert cert["decay_rate_per_sample"] < 1
        for ph in ("stance", "swing"):
            assert gs.contains(gs.nominal_array, ph)


def test_the_docs_table_reads_its_numbers_from_the_file(shipped):
    from toolkit.commands.certify import switching_markdown, switching_rows

    text = switching_markdown(SHIPPED)
    rows = switching_rows(shipped)
    assert len(rows) == 6 and text.count("\n| ") == 1 + 6  # the header's rule, then 6 rows
    for r in rows:
        assert f"| {r['group']} | {r['phase']} |" in text
        assert f"{r['decay_rate_per_sample']:.9f}" in text
        assert f"{r['falsified_worst_growth']:.9f}" in text
    assert shipped.provenance["command"] in text


def test_the_shipped_single_box_set_is_switching_certified_on_every_plant():
    """``solo12_switching.json`` (``sacpid certify``): one box per group in both phases, its
    proof re-checked on load against every plant of the family; the boxes stay inside the
    margin-certified ones of the legacy ``solo12.json`` and keep the nominal gains."""
    path = Path("data/gainsets/solo12_switching.json")
    gs = load_gain_set(path, verify=False)
    legacy = load_gain_set("data/gainsets/solo12.json", verify=False)
    assert gs.switching_certified and not gs.scheduled
    for g in gs.groups:
        cert = gs.switching[g]
        assert [len(cert["plants"][ph]) for ph in ("stance", "swing")] == [60, 56]
        assert 0.0 < cert["decay_rate_per_sample"] < 1.0
        assert cert["falsification"]["worst_growth_per_sample"] <= cert["decay_rate_per_sample"]
        lo, hi = gs.bounds[g]
        llo, lhi = legacy.bounds[g]
        assert np.all(lo >= llo - 1e-9) and np.all(hi <= lhi + 1e-9)
        assert lo[1] > 0.0  # the Ki floor: Ki = 0 holds the integral, no decay to prove
        assert gs.contains(gs.nominal)


def test_switching_step_proves_the_phases_of_the_families_trot() -> None:
    """Families that carry their robot's trot (Go1's 0.52 s: 260 samples a phase at 1 kHz) get
    a proof at those phases, searched and falsified there, not at the default trot's 225."""
    from toolkit.gait import TrotConfig
    from toolkit.plants import LinearizationConfig, PlantFamilies

    trot = TrotConfig(period=0.52, duty=0.5)
    fams = PlantFamilies("go1", {"KFE": FAMILY}, LinearizationConfig(trot=trot))
    gs = switching_gain_set(_margin_set(), fams, steps=1, bisection_steps=2, sweeps=0)
    proof = gs.switching["KFE"]
    assert proof["switching"]["phase_samples"] == {"stance": 260, "swing": 260}
    # The gait search ran two cycles of those phases (2 x 520 samples).
    assert proof["falsification"]["searches"]["gait"]["samples"] == 1040


def _shipped_edited(tmp_path: Path, edit) -> Path:
    doc = json.loads(Path("data/gainsets/solo12_switching.json").read_text())
    edit(doc)
    return _write(tmp_path, doc, "solo12_edited.json")


def _nudge(doc: dict, relative: float) -> str:
    """Scale one recorded plant's stiffness by ``1 + relative``; the plant's label."""
    row = doc["switching_certificate"]["HFE"]["plants"]["stance"][0]
    row["stiffness"] *= 1 + relative
    return row["label"]


def test_recorded_plants_are_compared_to_a_tolerance_not_bit_for_bit(tmp_path):
    # Another build of Pinocchio moves the last bits of a parameter, and can move one across
    # a rounding digit of the plant hash (pin 4.1 did, for two Go1 plants): the set stays
    # valid, its recorded plants being the robot's to PLANT_RTOL.
    def other_build(doc):
        _nudge(doc, 4e-12)
        doc["plant_hash"] = "0" * 64

    gs = load_gain_set(_shipped_edited(tmp_path, other_build), verify=False)
    assert gs.switching_certified and gs.plant_hash == "0" * 64


@pytest.mark.parametrize("relative", [1e-6, -1e-3])
def test_a_recorded_plant_that_moved_is_refused_in_one_line(tmp_path, relative):
    labels = []
    path = _shipped_edited(tmp_path, lambda doc: labels.append(_nudge(doc, relative)))
    with pytest.raises(ToolkitInputError, match=f"stance plant {labels[0]} is not the robot's"):
        load_gain_set(path, verify=False)


def test_a_set_that_records_no_plants_still_needs_its_hash(tmp_path):
    doc = json.loads(Path("data/gainsets/solo12.json").read_text())
    doc["plant_hash"] = "0" * 64
    with pytest.raises(ToolkitInputError, match="plant-family hash 000000000000"):
        load_gain_set(_write(tmp_path, doc), verify=False)
