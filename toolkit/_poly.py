"""Batched polynomial coefficient arithmetic: products and sums of rows of coefficients.

Every function works along the last axis of real coefficient arrays, highest power first, and
broadcasts over the leading (batch) axes. They are the one copy of the convolution and the
left padding that the loops (:mod:`toolkit.loops`), the margin engine, the certificate's step
check (:mod:`toolkit.certify.spec`), the validation (:mod:`toolkit.sim.validation`) and the
``margins`` command need; a base-layer module, so that any stage can use them.

Examples
--------
>>> polymul(np.array([1.0, 1.0]), np.array([1.0, -1.0]))      # (s + 1)(s - 1)
array([ 1.,  0., -1.])
>>> polyadd(np.array([1.0, 0.0, -1.0]), np.array([2.0, 3.0]))  # (s^2 - 1) + (2 s + 3)
array([1., 2., 2.])
"""

from __future__ import annotations

import numpy as np

from toolkit.errors import ToolkitInputError

__all__ = ["pad_left", "polyadd", "polymul"]


def polymul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Product of polynomials along the last axis, broadcast over the batch axes.

    ``out[..., k] = sum_i a[..., i] b[..., k - i]``, accumulated in ascending ``i`` from 0
    (so every result is bit-for-bit that of the same loop written out by hand). Unlike
    :func:`numpy.polymul`, leading zeros are kept: the width is always ``na + nb - 1``.

    Parameters
    ----------
    a : array_like, shape (..., na)
    b : array_like, shape (..., nb)
        Real coefficients, highest power first; the batch shapes ``a.shape[:-1]`` and
        ``b.shape[:-1]`` broadcast.

    Returns
    -------
    ndarray, shape (broadcast batch, na + nb - 1)

    Examples
    --------
    >>> a = np.array([[1.0, 2.0], [0.0, 1.0]])      # s + 2 and 1 (a leading zero)
    >>> polymul(a[:, None, :], np.array([[1.0, 3.0]])).shape
    (2, 1, 3)
    >>> polymul(a, np.array([1.0, 3.0]))            # times (s + 3)
    array([[1., 5., 6.],
           [0., 1., 3.]])
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    shape = np.broadcast_shapes(a.shape[:-1], b.shape[:-1])
    nb = b.shape[-1]
    out = np.zeros((*shape, a.shape[-1] + nb - 1))
    for i in range(a.shape[-1]):
        out[..., i : i + nb] += a[..., i : i + 1] * b
    return out


def pad_left(c: np.ndarray, width: int) -> np.ndarray:
    """Coefficients ``c`` with leading zeros up to ``width`` along the last axis (a copy).

    The polynomial is unchanged (its highest powers get zero coefficients); a ``c`` already
    ``width`` wide is copied as it is.

    Parameters
    ----------
    c : array_like, shape (..., n)
    width : int
        At least ``n``.

    Returns
    -------
    ndarray, shape (..., width)

    Examples
    --------
    >>> pad_left(np.array([[1.0, 2.0]]), 4)
    array([[0., 0., 1., 2.]])
    """
    c = np.asarray(c, float)
    if width < c.shape[-1]:
        raise ToolkitInputError(f"width {width} is below the {c.shape[-1]} coefficients")
    return np.concatenate([np.zeros((*c.shape[:-1], width - c.shape[-1])), c], axis=-1)


def polyadd(*polys: np.ndarray) -> np.ndarray:
    """Sum of polynomials of any widths (left-padded to the widest), batch axes broadcast.

    The terms are added in the order given, starting from 0.

    Parameters
    ----------
    *polys : array_like, shape (..., n_i)
        At least one.

    Returns
    -------
    ndarray, shape (broadcast batch, max n_i)

    Examples
    --------
    >>> polyadd(np.array([1.0, 2.0, 3.0]), np.array([[1.0], [2.0]]))
    array([[1., 2., 4.],
           [1., 2., 5.]])
    """
    arrays = [np.asarray(q, float) for q in polys]
    width = max(q.shape[-1] for q in arrays)
    out = np.zeros((*np.broadcast_shapes(*(q.shape[:-1] for q in arrays)), width))
    for q in arrays:
        out = out + pad_left(q, width)
    return out
