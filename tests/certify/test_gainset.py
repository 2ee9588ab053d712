"""The GainSet artefact: membership, projection, validation of malformed input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from toolkit.certify.gainset import GainSet
from toolkit.errors import ToolkitInputError


def _gs():
    return GainSet(
        robot="solo12",
        groups=("A", "B"),
        bounds={"A": ((1, 0, 0.1), (2, 1, 0.2)), "B": ((3, 0, 0.3), (4, 0, 0.4))},
        nominal={"A": (1.5, 0.5, 0.15), "B": (3.5, 0, 0.35)},
        hand_tuned={},
    )


def test_contains_and_clip():
    gs = _gs()
    assert gs.contains(gs.nominal)
    assert gs.contains(gs.lower) and gs.contains(gs.upper)
    assert not gs.contains(np.array([[2.1, 0.5, 0.15], [3.5, 0, 0.35]]))
    assert not gs.contains(np.array([[np.nan, 0.5, 0.15], [3.5, 0, 0.35]]))
    clipped = gs.clip(np.array([[9.0, -1.0, np.nan], [0.0, 0.0, 1.0]]))
    np.testing.assert_allclose(clipped, [[2.0, 0.0, 0.15], [3.0, 0.0, 0.4]])
    assert gs.contains(clipped)
    np.testing.assert_allclose(gs.hand_tuned_array, [[3, 0, 0.3], [3, 0, 0.3]])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"nominal": {"A": (5, 0, 0.1), "B": (3.5, 0, 0.35)}}, "outside its bounds"),
        ({"nominal": {"A": (1.5, 0.5, 0.15)}}, "lacks group 'B'"),
        ({"bounds": {"A": ((2, 0, 0), (1, 0, 0)), "B": ((3, 0, 0), (4, 0, 0))}}, "exceeds"),
        ({"nominal": {"A": (1.5, -1, 0.1), "B": (3.5, 0, 0.35)}}, ">= 0"),
        ({"nominal": {"A": (1.5, np.nan, 0.1), "B": (3.5, 0, 0.35)}}, "finite"),
        ({"groups": ("A", "A")}, "unique"),
    ],
)
def test_bad_gain_sets_are_rejected(change, message):
    base = {
        "robot": "solo12",
        "groups": ("A", "B"),
        "bounds": {"A": ((1, 0, 0.1), (2, 1, 0.2)), "B": ((3, 0, 0.3), (4, 0, 0.4))},
        "nominal": {"A": (1.5, 0.5, 0.15), "B": (3.5, 0, 0.35)},
        "hand_tuned": {},
    }
    base.update(change)
    with pytest.raises(ToolkitInputError, match=message):
        GainSet(**base)


def test_wrong_shape_is_rejected():
    with pytest.raises(ToolkitInputError, match=r"shape \(2, 3\)"):
        _gs().contains(np.zeros((3, 3)))
    with pytest.raises(ToolkitInputError, match="lack group"):
        _gs().clip({"A": (1, 0, 0.1)})


def test_json_round_trip_keeps_everything():
    gs = _gs()
    back = GainSet.from_dict(gs.to_dict())
    np.testing.assert_allclose(back.upper, gs.upper)
    assert back.groups == gs.groups and back.spec == gs.spec


def test_malformed_documents_name_the_problem():
    doc = _gs().to_dict()
    del doc["bounds"]
    with pytest.raises(ToolkitInputError, match="missing key"):
        GainSet.from_dict(doc)
    doc = _gs().to_dict()
    doc["spec"]["max_mss"] = 2
    with pytest.raises(ToolkitInputError, match="unknown key 'max_mss'"):
        GainSet.from_dict(doc)
    with pytest.raises(ToolkitInputError, match="JSON object"):
        GainSet.from_dict([1, 2])


def _scheduled():
    schedule = {
        "stance": {"A": ((1.2, 0, 0.12), (2, 1, 0.4)), "B": ((3, 0, 0.3), (4, 0, 0.6))},
        "swing": {"A": ((0.5, 0, 0.05), (1.8, 0.8, 0.2)), "B": ((1, 0, 0.1), (4, 0, 0.4))},
    }
    return GainSet(
        robot="solo12",
        groups=("A", "B"),
        bounds={"A": ((1, 0, 0.1), (2, 1, 0.2)), "B": ((3, 0, 0.3), (4, 0, 0.4))},
        nominal={"A": (1.5, 0.5, 0.15), "B": (3.5, 0, 0.35)},
        hand_tuned={},
        schedule=schedule,
    )


def test_schedule_selects_the_phase_boxes():
    gs = _scheduled()
    assert gs.scheduled and not _gs().scheduled
    np.testing.assert_allclose(gs.phase_lower("swing"), [[0.5, 0, 0.05], [1, 0, 0.1]])
    np.testing.assert_allclose(gs.phase_upper("stance"), [[2, 1, 0.4], [4, 0, 0.6]])
    np.testing.assert_allclose(gs.phase_lower(None), gs.lower)  # None: the common boxes
    low_swing = np.array([[0.6, 0, 0.06], [1.5, 0, 0.15]])
    assert gs.contains(low_swing, "swing")
    assert not gs.contains(low_swing, "stance") and not gs.contains(low_swing)
    np.testing.assert_allclose(
        gs.clip(np.array([[0.0, 0, 0.0], [9, 0, 9]]), "swing"), [[0.5, 0, 0.05], [4, 0, 0.4]]
    )
    # An unscheduled set answers every phase with its common boxes.
    np.testing.assert_allclose(_gs().phase_upper("swing"), _gs().upper)
    with pytest.raises(ToolkitInputError, match="phase must be one of"):
        gs.phase_lower("flight")


def test_schedule_round_trips_and_is_validated():
    gs = _scheduled()
    back = GainSet.from_dict(json.loads(json.dumps(gs.to_dict())))
    for phase in ("stance", "swing"):
        np.testing.assert_array_equal(back.phase_lower(phase), gs.phase_lower(phase))
        np.testing.assert_array_equal(back.phase_upper(phase), gs.phase_upper(phase))
    assert "schedule" not in _gs().to_dict()
    d = gs.to_dict()
    d["schedule"]["swing"]["A"]["lower"] = [1.6, 0, 0.05]  # excludes the nominal Kp 1.5
    with pytest.raises(ToolkitInputError, match="outside its swing box"):
        GainSet.from_dict(d, source="f.json")
    d = gs.to_dict()
    del d["schedule"]["stance"]
    with pytest.raises(ToolkitInputError, match="phases"):
        GainSet.from_dict(d, source="f.json")
    d = gs.to_dict()
    del d["schedule"]["stance"]["B"]
    with pytest.raises(ToolkitInputError, match="stance lacks group 'B'"):
        GainSet.from_dict(d, source="f.json")
