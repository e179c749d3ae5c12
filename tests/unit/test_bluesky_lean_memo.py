"""The memo of BlueSky's pure conversions (app.adapters.bluesky_lean.memo_last): reused only for the same
arguments bit for bit, and never handing out its own arrays."""

from __future__ import annotations

import numpy as np

from app.adapters.bluesky_lean import memo_last


def counted():
    calls: list[int] = []

    def double(h, k=1.0):
        calls.append(1)
        return h * 2.0 * k, h + k

    return memo_last(double), calls


def test_the_same_arguments_reuse_the_last_result_as_fresh_copies() -> None:
    f, calls = counted()
    h = np.array([1.0, 2.0, 3.0])
    a, _ = f(h)
    a[0] = 99.0  # a caller writing into its result (BlueSky does, e.g. ap.tas[idx] = ...)
    b, _ = f(h.copy())
    c, _ = f(h.copy())
    assert len(calls) == 1
    assert b.tolist() == [2.0, 4.0, 6.0] and b is not c
    b[1] = -1.0
    assert f(h)[0].tolist() == [2.0, 4.0, 6.0]


def test_arguments_differing_in_a_bit_dtype_shape_or_type_are_computed_again() -> None:
    f, calls = counted()
    f(np.array([0.0, 1.0]))
    f(np.array([-0.0, 1.0]))  # equal as numbers, not bit for bit
    f(np.array([-0.0, 1.0], dtype=np.float32))
    f(np.array([-0.0]))
    f(np.array([-0.0]), 2.0)
    f(np.array([-0.0]), np.float64(2.0))
    assert len(calls) == 6
    h = np.array([5.0, 6.0])
    f(h)
    h[1] = 7.0  # the memo keeps its own copy of the arguments
    assert f(h)[0].tolist() == [10.0, 14.0] and len(calls) == 8
