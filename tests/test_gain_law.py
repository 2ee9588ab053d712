"""The gain law (:class:`toolkit.gain_law.GainLaw`) against a plain numpy reference, bit for bit.

The reference is the law as its docstring writes it: the action's non-finite entries read as 0,
the action clipped to ``[-1, 1]``, then ``g + a * (max_delta_fraction * (upper - lower))``
(delta; the per-decision step is one constant per box, so the reference groups it as the law
does: float products are not associative) or ``lower + (a + 1) / 2 * (upper - lower)``
(absolute), then the projection (non-finite gains read as nominal, clipped to the box; with
projection off only the repair and negatives to 0). :meth:`GainLaw.apply_into` (the deployed
runtime's path, preallocated buffers) and :meth:`GainLaw.apply` (the env's) must give the same
bytes as the reference on random and hostile actions (NaN, infinities, huge values, -0.0,
subnormals, float32, integers, lists).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from toolkit.errors import ToolkitInputError
from toolkit.gain_law import GainLaw

MODES = [("delta", True), ("delta", False), ("absolute", True), ("absolute", False)]
F32_MAX = float(np.finfo(np.float32).max)
SPECIAL = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0, -1.0, 1e30, -1e30, F32_MAX, 5e-324, 1e300]


def _same(a: np.ndarray, b: np.ndarray) -> None:
    """Equal values (``assert_array_equal``: a readable diff) and the same dtype, shape and
    bytes (which also tells ``-0.0`` from ``0.0`` and NaN payloads apart)."""
    np.testing.assert_array_equal(a, b)
    assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _reference(law: GainLaw, current: np.ndarray, action: object) -> tuple[np.ndarray, ...]:
    """``(requested, applied)`` of the documented law, written plainly (new arrays)."""
    lower, upper, nominal = law.lower, law.upper, law.nominal
    a = np.asarray(action, dtype=float).reshape(lower.shape)
    a = np.clip(np.where(np.isfinite(a), a, 0.0), -1.0, 1.0)
    if law.mode == "delta":
        requested = current + a * (law.max_delta_fraction * (upper - lower))
    else:
        requested = lower + (a + 1.0) / 2.0 * (upper - lower)
    repaired = np.where(np.isfinite(requested), requested, nominal)
    if law.project_gains:
        return requested, np.clip(repaired, lower, upper)
    return requested, np.maximum(repaired, 0.0)


def _law(mode: str, project: bool, n_groups: int = 6, seed: int = 0) -> GainLaw:
    """Random boxes, one of zero width in every gain column (a Ki box of ``[0, 0]``)."""
    rng = np.random.default_rng(seed)
    lower = rng.uniform(0.0, 5.0, (n_groups, 3))
    upper = lower + rng.uniform(0.1, 3.0, (n_groups, 3))
    upper[0] = lower[0]
    nominal = lower + rng.uniform(0.0, 1.0, (n_groups, 3)) * (upper - lower)
    return GainLaw(lower, upper, nominal, mode, 0.07, project)


def _actions(law: GainLaw, n: int, seed: int) -> list[np.ndarray]:
    """Random actions over ``[-3, 3]``, every third with hostile entries, float64 and
    float32."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        a = rng.uniform(-3.0, 3.0, law.action_size)
        if k % 3 == 0:
            a[rng.integers(0, law.action_size, 5)] = rng.choice(SPECIAL, 5)
        with np.errstate(over="ignore"):  # float32 casts 1e300 to inf (silently here)
            out.append(a.astype(np.float32) if k % 2 else a)
    return out


@pytest.mark.parametrize(("mode", "project"), MODES)
def test_the_law_matches_the_reference_bit_for_bit(mode: str, project: bool) -> None:
    """300 decisions chained (each from the last applied gains, or from a gain outside the
    box, NaN or infinite): apply_into (with and without an applied buffer), apply and the
    reference give the same bytes, without a warning."""
    law = _law(mode, project)
    rng = np.random.default_rng(1)
    requested, applied = np.empty(law.shape), np.empty(law.shape)
    current = law.nominal.copy()
    repaired = 0
    actions = _actions(law, 300, seed=2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the finiteness checks are silent on any action
        for k, action in enumerate(actions):
            if k % 10 == 0:  # hostile current gains (projection off keeps any finite gain)
                current = current.copy()
                current.flat[rng.integers(0, current.size)] = rng.choice([np.nan, np.inf, -7.0])
            want_req, want = _reference(law, current, action)
            if k % 2:  # into the caller's applied gains, or a new array
                assert law.apply_into(current, action, requested, applied) is applied
                got = applied
            else:
                got = law.apply_into(current, action, requested)
                assert got is not applied and got is not current
            _same(requested, want_req)
            _same(got, want)
            req2, applied2 = law.apply(current, action)
            _same(req2, want_req)
            _same(applied2, want)
            repaired += not np.isfinite(want_req).all()
            current = applied2
    # Delta mode reads the current gains: the non-finite ones went through the repair.
    assert repaired >= 10 if mode == "delta" else repaired == 0
    assert np.isfinite(current).all()


@pytest.mark.parametrize(("mode", "project"), MODES)
def test_hostile_actions_one_by_one(mode: str, project: bool) -> None:
    """Every special value in every position, as float64, float32, a list, an (n_groups, 3)
    array and integers: the reference's bytes, and the caller's action left as it was."""
    law = _law(mode, project, n_groups=2, seed=3)
    current = law.nominal.copy()
    requested, applied = np.empty(law.shape), np.empty(law.shape)
    base = np.linspace(-0.9, 0.9, law.action_size)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for v in SPECIAL:
            for i in range(law.action_size):
                a = base.copy()
                a[i] = v
                with np.errstate(over="ignore"):  # 1e300 to float32: inf
                    a32 = a.astype(np.float32)
                for action in (a, a32, a.tolist(), a.reshape(law.shape)):
                    kept = np.array(action, copy=True)
                    want_req, want = _reference(law, current, action)
                    law.apply_into(current, action, requested, applied)
                    _same(requested, want_req)
                    _same(applied, want)
                    _same(law.apply(current, action)[1], want)
                    _same(np.asarray(action), kept)
        ints = np.arange(law.action_size) - 2  # -2 .. 3: integers beyond [-1, 1]
        _same(law.apply_into(current, ints, requested, applied), _reference(law, current, ints)[1])


@pytest.mark.parametrize("mode", ["delta", "absolute"])
def test_an_overflow_gives_the_nominal_gains_as_apply_does(mode: str) -> None:
    """A box wider than the float range: the requested gains overflow to infinity, and the
    projection puts the nominal gains in (the reference's floats, in apply_into and apply)."""
    big = np.finfo(float).max
    current = np.array([[big, 0.25, 0.25]])
    action = np.array([1.0, 1.0, -1.0])
    requested, applied = np.empty((1, 3)), np.empty((1, 3))
    with np.errstate(over="ignore"):  # the overflows themselves warn, as they did
        law = GainLaw(np.array([[-big, 0.0, 0.0]]), np.array([[big, 1.0, 1.0]]),
                      np.array([[0.5, 0.5, 0.5]]), mode, 1.0)  # fmt: skip
        want_req, want = _reference(law, current, action)
        law.apply_into(current, action, requested, applied)
        got_req, got = law.apply(current, action)
    assert np.isinf(want_req[0, 0]) and want[0, 0] == 0.5
    _same(requested, want_req)
    _same(applied, want)
    _same(got_req, want_req)
    _same(got, want)


def test_applied_may_be_the_current_gains() -> None:
    """Delta mode reads ``current`` before writing ``applied``: the same memory works."""
    law = _law("delta", True)
    gains = law.nominal.copy()
    requested = np.empty(law.shape)
    for action in _actions(law, 20, seed=5):
        want = _reference(law, gains, action)[1]
        assert law.apply_into(gains, action, requested, gains) is gains
        _same(gains, want)


def test_project_broadcasts_and_repairs_as_documented() -> None:
    """One (kp, ki, kd) triple broadcasts over the groups; NaN and infinities read as
    nominal; with projection off negatives go to 0 and gains outside the box stay."""
    on, off = _law("delta", True, n_groups=3), _law("delta", False, n_groups=3)
    triple = np.array([np.nan, -np.inf, 100.0])
    for law in (on, off):
        want = np.where(np.isfinite(np.broadcast_to(triple, law.shape)), triple, law.nominal)
        want = np.clip(want, law.lower, law.upper) if law.project_gains else want
        _same(law.project(triple), want)
        _same(law.fallback_gains(), law.project(law.nominal))
    assert (off.project(triple)[:, 2] == 100.0).all()
    _same(off.project(-np.ones(off.shape)), np.zeros(off.shape))


def test_bad_actions_and_buffers_are_refused() -> None:
    """One-line ToolkitInputErrors: a wrong-size or non-numeric action (from apply and
    apply_into alike), and buffers of another shape or dtype, or the same array twice."""
    law = _law("absolute", True, n_groups=2)
    req, out = np.empty(law.shape), np.empty(law.shape)
    wrong = r"action must have 6 values \(shape \(6,\) or \(2, 3\)\), got shape \(5,\)"
    with pytest.raises(ToolkitInputError, match=wrong):
        law.apply(None, np.zeros(5))
    with pytest.raises(ToolkitInputError, match=wrong):
        law.apply_into(None, np.zeros(5, np.float32), req, out)
    with pytest.raises(ToolkitInputError, match="got a ragged or non-numeric action"):
        law.apply_into(None, [[1.0, 2.0], [3.0]], req, out)
    with pytest.raises(ToolkitInputError, match="got a ragged or non-numeric action"):
        law.apply(None, np.array(["a"] * 6))
    zeros = np.zeros(6)
    for r, o in [
        (np.empty((3, 2)), out),
        (req, np.empty(law.shape, np.float32)),
        (req, req),
        (req, [[0.0] * 3] * 2),
    ]:
        with pytest.raises(ToolkitInputError, match=r"needs float64 arrays of shape \(2, 3\)"):
            law.apply_into(None, zeros, r, o)  # type: ignore[arg-type]
    with pytest.raises(ToolkitInputError, match=r"requested \(not the current gains\)"):
        law.apply_into(req, zeros, req)
