"""The GainSet artefact: membership, projection, validation of malformed input."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.errors import ToolkitInputError
from toolkit.gainset import GainSet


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
