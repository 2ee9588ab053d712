"""The one copy of the batched polynomial product and padded sum (toolkit._poly)."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit._poly import pad_left, polyadd, polymul
from toolkit.errors import ToolkitInputError


def test_polymul_is_the_convolution_of_every_row_pair() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(4, 1, 3)), rng.normal(size=(1, 5, 4))
    out = polymul(a, b)
    assert out.shape == (4, 5, 6)
    for i in range(4):
        for j in range(5):
            np.testing.assert_allclose(out[i, j], np.convolve(a[i, 0], b[0, j]), rtol=1e-13)


def test_polymul_keeps_leading_zeros_and_sums_in_ascending_order() -> None:
    # numpy's polymul trims the leading zero; the batched product keeps the width
    assert polymul(np.array([0.0, 1.0, 2.0]), np.array([1.0, 1.0])).tolist() == [0, 1, 3, 2]
    # the same floating-point operations as the loop written out (a[0] b[k] first)
    a, b = np.array([1e16, 1.0, -1e16]), np.array([1.0, 1.0])
    by_hand = np.zeros(4)
    for i in range(3):
        by_hand[i : i + 2] += a[i] * b
    assert polymul(a, b).tobytes() == by_hand.tobytes()


def test_polyadd_left_pads_and_broadcasts() -> None:
    p = polyadd(np.array([1.0, 0.0, -1.0]), np.array([[2.0, 3.0], [0.0, 1.0]]), np.array([5.0]))
    assert p.tolist() == [[1.0, 2.0, 7.0], [1.0, 0.0, 5.0]]
    np.testing.assert_array_equal(polyadd(np.array([1.0, 2.0])), [1.0, 2.0])
    # the terms are added in the order given: (1e16 + 1) - 1e16 rounds, as a sum() does
    terms = (np.array([1e16]), np.array([0.0, 1.0]), np.array([-1e16]))
    assert polyadd(*terms).tobytes() == sum(pad_left(t, 2) for t in terms).tobytes()


def test_pad_left() -> None:
    out = pad_left(np.array([[1.0, 2.0], [3.0, 4.0]]), 3)
    assert out.tolist() == [[0.0, 1.0, 2.0], [0.0, 3.0, 4.0]]
    c = np.array([1.0, 2.0])
    same = pad_left(c, 2)
    assert same.tolist() == [1.0, 2.0] and same is not c
    with pytest.raises(ToolkitInputError, match="width 1"):
        pad_left(c, 1)
