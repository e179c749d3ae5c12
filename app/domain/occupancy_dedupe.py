"""Compiled de-duplication of the space-time grid's candidates (row indices), without sorting.

An obstacle is filed under every cell its reach box touches, so the rows gathered from several cells
repeat. :func:`unique_rows` and :func:`unique_pairs` drop the repeats in one pass with a stamp array
(one int64 per grid row: the token of the last query box that took the row), instead of ``np.unique``'s
sort. The callers screen every pair once and do not depend on the order (validity is a conjunction,
delta a maximum, blockers a set).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def unique_rows(rows: np.ndarray, stamp: np.ndarray, token: int) -> np.ndarray:
    """``rows`` without repeats, in first-seen order; marks them in ``stamp`` with ``token``."""
    out = np.empty(len(rows), dtype=np.int64)
    n = 0
    for r in rows:
        if stamp[r] != token:
            stamp[r] = token
            out[n] = r
            n += 1
    return out[:n]


@njit(cache=True, nogil=True)
def unique_pairs(
    box: np.ndarray, rows: np.ndarray, stamp: np.ndarray, token0: int
) -> tuple[np.ndarray, np.ndarray]:
    """The (box[k], rows[k]) pairs without repeats, ``box`` non-decreasing; box b uses token
    ``token0 + b`` in ``stamp``."""
    ob = np.empty(len(rows), dtype=np.int64)
    orow = np.empty(len(rows), dtype=np.int64)
    n = 0
    for k in range(len(rows)):
        r = rows[k]
        t = token0 + box[k]
        if stamp[r] != t:
            stamp[r] = t
            ob[n] = box[k]
            orow[n] = r
            n += 1
    return ob[:n], orow[:n]
