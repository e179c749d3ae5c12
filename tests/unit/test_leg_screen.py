"""The compiled leg screen agrees with GEOS (shapely) on segment-to-footprint distances, and the edge
store keeps every row's edges through inserts, deletes and compaction."""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPolygon, Point, Polygon, box

from app.domain.footprint_edges import EdgeStore, ring_edges
from app.domain.planning.leg_screen import segment_footprint_distance


def _footprints(rng: np.random.Generator, n: int) -> list:
    out = []
    for i in range(n):
        x, y = rng.uniform(-500, 500, size=2)
        kind = i % 5
        if kind == 0:  # an ellipse-like convex hull (an OV)
            out.append(
                shapely.affinity.scale(Point(x, y).buffer(rng.uniform(20, 200)), 1.0, rng.uniform(0.3, 1))
            )
        elif kind == 1:  # a buffered segment (a corridor piece)
            out.append(
                LineString([(x, y), (x + rng.uniform(-300, 300), y + rng.uniform(-300, 300))]).buffer(54.0)
            )
        elif kind == 2:  # concave, with a hole
            outer = box(x - 200, y - 200, x + 200, y + 200).difference(box(x - 50, y, x + 50, y + 250))
            out.append(Polygon(outer.exterior.coords, [Point(x, y - 100).buffer(40).exterior.coords]))
        elif kind == 3:  # two parts
            out.append(MultiPolygon([box(x, y, x + 60, y + 60), box(x + 150, y, x + 210, y + 90)]))
        else:  # a random star (concave)
            ang = np.sort(rng.uniform(0, 2 * np.pi, size=9))
            rad = rng.uniform(30, 250, size=9)
            out.append(Polygon(np.column_stack([x + rad * np.cos(ang), y + rad * np.sin(ang)])).buffer(0))
    return out


def test_distances_match_shapely_on_every_kind_of_footprint():
    rng = np.random.default_rng(3)
    geoms = np.array(_footprints(rng, 60), dtype=object)
    start, count, edges = ring_edges(geoms)
    m = 400
    p = rng.uniform(-800, 800, size=(m, 2))
    q = p + rng.uniform(-400, 400, size=(m, 2))
    q[:40] = p[:40]  # points (zero-length connections)
    ref = shapely.distance(shapely.linestrings(np.stack([p, q], axis=1))[:, None], geoms[None, :])
    got = np.array(
        [
            [segment_footprint_distance(*p[i], *q[i], edges, start[k], count[k]) for k in range(len(geoms))]
            for i in range(m)
        ]
    )
    assert (ref == 0).sum() > 100 and (ref > 0).sum() > 1000  # inside, crossing and clear cases
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)
    for req in (1.0, 54.0, 150.0):  # the screen's decision, bit for bit
        assert np.array_equal((got < req) | (got <= 0), (ref < req) | (ref <= 0))


def test_segment_inside_a_hole_is_clear_of_the_ring_around_it():
    ring = Polygon(box(-100, -100, 100, 100).exterior.coords, [box(-60, -60, 60, 60).exterior.coords])
    start, count, edges = ring_edges(np.array([ring], dtype=object))
    d = segment_footprint_distance(-10.0, 0.0, 10.0, 0.0, edges, start[0], count[0])
    assert d == shapely.distance(LineString([(-10, 0), (10, 0)]), ring) == 50.0
    assert segment_footprint_distance(-80.0, 0.0, -70.0, 0.0, edges, start[0], count[0]) == 0.0


def test_edge_store_keeps_rows_through_deletes_and_compaction():
    rng = np.random.default_rng(8)
    store = EdgeStore(capacity_rows=16)
    compactions = []
    inner = store._compact
    store._compact = lambda live: (compactions.append(len(live)), inner(live))  # type: ignore[method-assign]
    geoms: dict[int, object] = {}
    next_row = 0
    for step in range(60):
        k = int(rng.integers(50, 200))
        rows = np.arange(next_row, next_row + k)
        next_row += k
        store.grow_rows(next_row)
        batch = _footprints(rng, k)
        store.put(rows, np.array(batch, dtype=object))
        geoms.update(zip(rows.tolist(), batch, strict=True))
        if step % 2:
            gone = rng.choice(sorted(geoms), size=len(geoms) // 2, replace=False).tolist()
            store.drop(gone)
            for r in gone:
                del geoms[r]
    assert compactions  # the buffer was compacted at least once
    assert store._used - store._dead == sum(int(store.count[r]) for r in geoms)
    for row, g in geoms.items():
        s, c = int(store.start[row]), int(store.count[row])
        np.testing.assert_array_equal(store.edges[s : s + c], ring_edges(np.array([g], dtype=object))[2])
