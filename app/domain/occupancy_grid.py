"""A space-time grid over 4D obstacles: which of them may come near a box during a time range.

Frames and units: local metres, POSIX seconds. Cells are ``cell_m`` metres square by ``bin_s`` seconds.
An obstacle is filed, by *row* (its place in the column arrays), under every cell that its reach box
touches during its time bins; the reach box is its footprint's bounding box, widened to its Gaussian's
6-sigma box when it has one (the probabilistic term looks that far). A query asks, for m boxes each with
a time range and a padding, which rows share a cell with them: a superset of the obstacles whose reach
box meets the padded box while their time ranges overlap. The callers screen those pairs exactly.

The cost of a query is the number of cells it touches and the obstacles filed there, not the size of
the index: thousands of live flights cost no more per query than a few, where they do not crowd the
same cells. Obstacles filed under more than ``max_keys`` cells (huge or long ones) are *wide*: paired
with every query box. The column arrays grow by doubling; deleted rows are recycled.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from app.domain.footprint_edges import EdgeStore
from app.domain.occupancy_dedupe import unique_pairs, unique_rows

if TYPE_CHECKING:  # (occupancy imports this module)
    from app.domain.occupancy import ObstacleArrays

_COORD = 2048  # cell coordinates are clamped to [-_COORD, _COORD) (at 500 m cells: +-1,024 km)
_SHIFT = 4096
_UNION_KEYS = 12  # a query whose boxes' union covers at most this many keys pairs every box with it
#: the column arrays (name, per-row shape, dtype)
_COLUMNS: tuple[tuple[str, tuple[int, ...], type], ...] = (
    ("bounds", (4,), float),
    ("t0", (), float),
    ("t1", (), float),
    ("alt_lo", (), float),
    ("alt_hi", (), float),
    ("gauss", (), bool),
    ("mean", (2,), float),
    ("icov", (2, 2), float),
    ("reach", (), float),
)


class SpaceTimeGrid:
    """Rows of obstacle columns filed under (time bin, cell x, cell y) keys. Not thread-safe.

    The columns (by row) are those of :class:`~app.domain.occupancy.ObstacleArrays`, plus ``owners``."""

    geoms: np.ndarray
    owners: np.ndarray
    bounds: np.ndarray
    t0: np.ndarray
    t1: np.ndarray
    alt_lo: np.ndarray
    alt_hi: np.ndarray
    gauss: np.ndarray
    mean: np.ndarray
    icov: np.ndarray
    reach: np.ndarray

    def __init__(self, bin_s: float, cell_m: float = 500.0, max_keys: int = 2048) -> None:
        if not (bin_s > 0 and cell_m > 0):
            raise ValueError("bin_s and cell_m must be > 0")
        self.bin_s, self.cell_m, self.max_keys = float(bin_s), float(cell_m), int(max_keys)
        self._cells: dict[int, set[int]] = {}
        self._cached: dict[int, np.ndarray] = {}
        self._keys: dict[int, np.ndarray] = {}  # row -> the keys it is filed under
        self.wide: set[int] = set()
        self._wide_rows = np.zeros(0, dtype=np.int64)
        self._free: list[int] = []
        self._size = 0  # rows in use or free
        cap = 1024
        self.geoms = np.empty(cap, dtype=object)
        self.owners = np.empty(cap, dtype=object)
        for name, shape, dtype in _COLUMNS:
            setattr(self, name, np.zeros((cap, *shape), dtype=dtype))
        self.edge_store = EdgeStore(cap)  # each row's footprint as edges (the compiled screen's)
        self._stamp = np.full(cap, -1, dtype=np.int64)  # de-duplication marks (occupancy_dedupe)
        self._token = 0

    def __len__(self) -> int:
        return self._size - len(self._free)

    # ------------------------------------------------------------------ mutation
    def _rows(self, k: int) -> list[int]:
        rows = [self._free.pop() for _ in range(min(k, len(self._free)))]
        need = k - len(rows)
        if need:
            cap = len(self.t0)
            if self._size + need > cap:
                new = max(2 * cap, self._size + need)
                self.geoms = np.concatenate([self.geoms, np.empty(new - cap, dtype=object)])
                self.owners = np.concatenate([self.owners, np.empty(new - cap, dtype=object)])
                for name, shape, dtype in _COLUMNS:
                    old = getattr(self, name)
                    setattr(self, name, np.concatenate([old, np.zeros((new - cap, *shape), dtype=dtype)]))
                self.edge_store.grow_rows(new)
                self._stamp = np.concatenate([self._stamp, np.full(new - cap, -1, dtype=np.int64)])
            rows.extend(range(self._size, self._size + need))
            self._size += need
        return rows

    def _box_keys(self, box: np.ndarray, t0: float, t1: float) -> np.ndarray | None:
        """The keys of a reach box (minx, miny, maxx, maxy) over [t0, t1]; None beyond max_keys."""
        c = self.cell_m
        x0, y0 = _clamp(math.floor(box[0] / c)), _clamp(math.floor(box[1] / c))
        x1, y1 = _clamp(math.floor(box[2] / c)), _clamp(math.floor(box[3] / c))
        b0, b1 = math.floor(t0 / self.bin_s), math.floor(t1 / self.bin_s)
        if (x1 - x0 + 1) * (y1 - y0 + 1) * (b1 - b0 + 1) > self.max_keys:
            return None
        # every (bin, x, y) of the box by broadcasting (the order of an "ij" meshgrid, then _encode)
        tb = np.arange(b0, b1 + 1, dtype=np.int64)[:, None, None] * _SHIFT
        cx = np.arange(x0 + _COORD, x1 + 1 + _COORD, dtype=np.int64)[None, :, None]
        cy = np.arange(y0 + _COORD, y1 + 1 + _COORD, dtype=np.int64)[None, None, :]
        return ((tb + cx) * _SHIFT + cy).ravel()

    def insert(self, arr: ObstacleArrays) -> list[int]:
        """File the obstacles of ``arr`` (finite times); returns their rows."""
        rows = self._rows(len(arr))
        if not rows:
            return rows
        idx = np.asarray(rows, dtype=np.int64)
        self.geoms[idx] = arr.geoms
        self.owners[idx] = [o.owner for o in arr.obstacles]
        for name, _, _ in _COLUMNS:
            getattr(self, name)[idx] = getattr(arr, name)
        self.edge_store.put(idx, arr.geoms)
        boxes = reach_boxes(arr.bounds, arr.gauss, arr.mean, arr.reach)
        for k, row in enumerate(rows):
            keys = self._box_keys(boxes[k], float(arr.t0[k]), float(arr.t1[k]))
            if keys is None:
                self.wide.add(row)
                self._wide_rows = np.array(sorted(self.wide), dtype=np.int64)
                continue
            self._keys[row] = keys
            for key in keys.tolist():
                self._cells.setdefault(key, set()).add(row)
                self._cached.pop(key, None)
        return rows

    def delete(self, rows: list[int]) -> None:
        """Unfile rows (and recycle them)."""
        for row in rows:
            if row in self.wide:
                self.wide.discard(row)
                self._wide_rows = np.array(sorted(self.wide), dtype=np.int64)
            else:
                for key in self._keys.pop(row).tolist():
                    members = self._cells[key]
                    members.discard(row)
                    if not members:
                        del self._cells[key]
                    self._cached.pop(key, None)
            self.geoms[row] = None
            self.owners[row] = None
            self._free.append(row)
        self.edge_store.drop(rows)

    # ------------------------------------------------------------------ queries
    def _members(self, key: int) -> np.ndarray | None:
        got = self._cached.get(key)
        if got is None:
            members = self._cells.get(key)
            if members is None:
                return None
            got = self._cached[key] = np.fromiter(members, dtype=np.int64, count=len(members))
        return got

    def pairs(
        self, lo: np.ndarray, hi: np.ndarray, w0: np.ndarray, w1: np.ndarray, pad: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """(box index, row) pairs, each once, of rows sharing a cell with box i = [lo[i] - pad,
        hi[i] + pad] (metres, (m, 2) arrays) during [w0[i], w1[i]] (finite POSIX s), plus every wide row
        with every box."""
        m = len(lo)
        c, bs = self.cell_m, self.bin_s
        fast = self._pairs_in_union(lo, hi, w0, w1, pad)
        if fast is not None:
            return fast
        x0 = np.clip(np.floor((lo[:, 0] - pad) / c), -_COORD, _COORD - 1).astype(np.int64)
        y0 = np.clip(np.floor((lo[:, 1] - pad) / c), -_COORD, _COORD - 1).astype(np.int64)
        x1 = np.clip(np.floor((hi[:, 0] + pad) / c), -_COORD, _COORD - 1).astype(np.int64)
        y1 = np.clip(np.floor((hi[:, 1] + pad) / c), -_COORD, _COORD - 1).astype(np.int64)
        b0 = np.floor(w0 / bs).astype(np.int64)
        b1 = np.maximum(b0, np.floor(w1 / bs).astype(np.int64))
        nx, ny, nb = x1 - x0 + 1, y1 - y0 + 1, b1 - b0 + 1
        count = nx * ny * nb
        box = np.repeat(np.arange(m), count)
        off = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
        nyr, nxyr = np.repeat(ny, count), np.repeat(nx * ny, count)
        keys = _encode(
            np.repeat(b0, count) + off // nxyr,
            np.repeat(x0, count) + (off % nxyr) // nyr,
            np.repeat(y0, count) + off % nyr,
        )
        uniq, inv = np.unique(keys, return_inverse=True)
        members = [self._members(k) for k in uniq.tolist()]
        sizes = np.array([0 if r is None else len(r) for r in members], dtype=np.int64)
        parts_box, parts_row = [], []
        if sizes.any():
            flat = np.concatenate([r for r in members if r is not None])
            start = np.cumsum(sizes) - sizes
            per = sizes[inv]  # rows of each (box, key) entry
            total = int(per.sum())
            parts_box.append(np.repeat(box, per))
            parts_row.append(
                flat[np.repeat(start[inv], per) + np.arange(total) - np.repeat(np.cumsum(per) - per, per)]
            )
        if len(self._wide_rows):
            parts_box.append(np.repeat(np.arange(m), len(self._wide_rows)))
            parts_row.append(np.tile(self._wide_rows, m))
        if not parts_box:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty
        bi, ri = np.concatenate(parts_box), np.concatenate(parts_row)
        if len(parts_box) == 1:  # cell rows only: de-duplicate each box's (box non-decreasing)
            return unique_pairs(bi, ri, self._stamp, self._next_tokens(m))
        return unique_pairs(*_by_box(bi, ri), self._stamp, self._next_tokens(m))

    def _pairs_in_union(
        self, lo: np.ndarray, hi: np.ndarray, w0: np.ndarray, w1: np.ndarray, pad: float
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The pairs of every box with every row filed under the cells of the boxes' union, when that
        union is a few cells (the legs of one A* expansion, all near one node); else None."""
        c, bs = self.cell_m, self.bin_s
        x0 = _clamp(math.floor((float(lo[:, 0].min()) - pad) / c))
        y0 = _clamp(math.floor((float(lo[:, 1].min()) - pad) / c))
        x1 = _clamp(math.floor((float(hi[:, 0].max()) + pad) / c))
        y1 = _clamp(math.floor((float(hi[:, 1].max()) + pad) / c))
        b0, b1 = math.floor(float(w0.min()) / bs), math.floor(float(w1.max()) / bs)
        if (x1 - x0 + 1) * (y1 - y0 + 1) * (b1 - b0 + 1) > _UNION_KEYS:
            return None
        found = []
        for b in range(b0, b1 + 1):
            for cx in range(x0, x1 + 1):
                for cy in range(y0, y1 + 1):
                    rows = self._members((b * _SHIFT + cx + _COORD) * _SHIFT + cy + _COORD)
                    if rows is not None:
                        found.append(rows)
        if len(self._wide_rows):
            found.append(self._wide_rows)
        m = len(lo)
        if not found:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty
        rows = (
            unique_rows(np.concatenate(found), self._stamp, self._next_tokens(1))
            if len(found) > 1
            else found[0]
        )
        return np.repeat(np.arange(m), len(rows)), np.tile(rows, m)

    def _next_tokens(self, k: int) -> int:
        """The first of ``k`` fresh de-duplication tokens."""
        first = self._token
        self._token += k
        return first


def _by_box(bi: np.ndarray, ri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pairs ordered by box (stable), for :func:`unique_pairs`."""
    order = np.argsort(bi, kind="stable")
    return bi[order], ri[order]


def reach_boxes(bounds: np.ndarray, gauss: np.ndarray, mean: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """(k, 4) footprint bounds widened to mean +- reach where a Gaussian is known (metres)."""
    out = np.array(bounds, dtype=float).reshape(-1, 4)
    g = np.asarray(gauss, dtype=bool)
    if g.any():
        out[g, 0] = np.minimum(out[g, 0], mean[g, 0] - reach[g])
        out[g, 1] = np.minimum(out[g, 1], mean[g, 1] - reach[g])
        out[g, 2] = np.maximum(out[g, 2], mean[g, 0] + reach[g])
        out[g, 3] = np.maximum(out[g, 3], mean[g, 1] + reach[g])
    return out


def _clamp(v: int) -> int:
    return max(-_COORD, min(_COORD - 1, v))


def _encode(tb: np.ndarray, cx: np.ndarray, cy: np.ndarray) -> np.ndarray:
    """One int64 per (time bin, cell x, cell y) key (cell coordinates already clamped)."""
    return (tb.astype(np.int64) * _SHIFT + (cx + _COORD)) * _SHIFT + (cy + _COORD)
