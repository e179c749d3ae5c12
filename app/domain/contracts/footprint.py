"""Operational volumes from per-sample ellipses: windows, swept footprints, altitude bands.

Frames and units: local metres, POSIX seconds for times, metres for altitudes.

An OV covers one window ``[departure + k w, departure + (k + 1) w]`` (``w = window_s``, default 60 s;
the last window ends at the last sample). Its ellipses are those of the samples in the window (the
boundary samples belong to both neighbours). Its footprint is the union, over consecutive samples,
of the convex hull of the two circumscribed ellipse polygons: it contains every ellipse of the window
and the straight sweep between consecutive samples (where the aircraft are between two 1-s samples).
In chunks whose fleet was re-injected as several groups (a chunk boundary while the fleet straddled
a waypoint: bimodal along track), each group also gets its own ellipses (:func:`fit_cohorts`), swept
and added the same way. Windows in which aircraft arrive also hold the destination pad (a disc of the
re-injection radius around the last waypoint). At **bends** (a sample whose fleet ellipse had to be
bloated past ``SPLIT_Z_RATIO`` times the normal-theory radius: the fleet is curved around a turn or split
at a waypoint, and one ellipse of that banana reaches far beyond it, up to 150 m off the route) the
fleet's ellipse is replaced by the ellipses of its halves along the major axis, halved again while
still bloated (at most ``MAX_SPLIT_DEPTH`` times), when their areas add up to less (:func:`fit_pieces`);
each is fitted like the fleet's (a half of fewer than ``min_fit_points`` by the stated rule: to all its
points, containing every one). Any group with a validation set (more than ``min_fit_points`` aircraft)
can bloat, so any such group is split, and so is a bloated cohort ellipse (:func:`fit_cohorts`): a
thin fleet (1-2 m wide after direct-to guidance) bent by a 30-degree turn bloated one ellipse to
z = 8-14, 3-4 times its length, 40-90 m ahead of or behind every aircraft along the route. The sweep
then takes the convex hull of *all* the polygons of two consecutive samples. Its altitude band is the
sampled altitude range plus a margin, and its time range is widened by ``time_margin_s`` (2 s) on both
sides, so that neighbouring OVs overlap: an aircraft a second or two off the fleet's schedule at a
window boundary is still inside a valid OV.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import shapely

from app.domain.contracts.fitting import EllipseFit, altitude_band
from app.domain.contracts.sample_fits import CohortFits, GroupFit
from app.domain.contracts.simulation import Traces
from app.domain.volumes import Contract, Ellipse, OperationalVolume

POLYGON_VERTICES = 16  # circumscribed: +1 % area over 32, half the union time


def group_hulls(groups: Sequence[GroupFit]) -> np.ndarray:
    """Convex hull of each group's ellipse polygon and its copy moved by the group's shift."""
    verts = ellipse_vertices([g.fit.ellipse for g in groups])
    moved = verts + np.array([g.shift for g in groups])[:, None, :]
    return _hulls(np.concatenate([verts, moved], axis=1))


def ellipse_vertices(ellipses: Sequence[Ellipse], n: int = POLYGON_VERTICES) -> np.ndarray:
    """(m, n, 2) vertices of polygons circumscribing each ellipse (local metres)."""
    means = np.array([e.mean for e in ellipses], dtype=float)
    covs = np.array([e.cov for e in ellipses], dtype=float)
    z = np.array([e.z for e in ellipses], dtype=float)
    evals, evecs = np.linalg.eigh(covs)
    radii = z[:, None] * np.sqrt(np.maximum(evals, 0.0)) / np.cos(np.pi / n)
    ang = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    unit = np.stack([np.cos(ang), np.sin(ang)], axis=-1)  # (n, 2)
    local = unit[None, :, :] * radii[:, None, :]  # (m, n, 2) in eigen axes
    return np.einsum("mij,mkj->mki", evecs, local) + means[:, None, :]


def sweep_hulls(vertices: np.ndarray) -> np.ndarray:
    """Convex hulls of consecutive ellipse polygons, (m, n, 2) vertices -> (max(m - 1, 1),) polygons.

    A sample's n vertices may hold several polygons (pieces): the hull is of all of them.
    """
    if len(vertices) == 1:
        return _hulls(vertices[:1])
    return _hulls(np.concatenate([vertices[:-1], vertices[1:]], axis=1))  # (m-1, 2n, 2)


def _hulls(points: np.ndarray, indices: np.ndarray | None = None) -> np.ndarray:
    """Convex hulls of point sets: (m, k, 2) coordinates, or (K, 2) grouped by ``indices``.

    Each set goes to GEOS as one line string through its points (the hull of a geometry is that of
    its coordinates: the same polygon as of a multipoint, vertex for vertex), ~50 times faster to build
    than a multipoint of as many point geometries.
    """
    return shapely.convex_hull(shapely.linestrings(points, indices=indices))


def _outline(hulls: Sequence[shapely.Geometry] | np.ndarray) -> shapely.Polygon:
    geom = shapely.union_all(np.asarray(hulls))
    if geom.geom_type != "Polygon":  # should not happen: consecutive hulls overlap
        geom = shapely.convex_hull(geom)
    return shapely.Polygon(geom.exterior)  # drop any tiny interior holes: the footprint stays conservative


def sweep_footprint(vertices: np.ndarray) -> shapely.Polygon:
    """Union over consecutive samples of the convex hull of their ellipse polygons; (m, n, 2) vertices."""
    return _outline(sweep_hulls(vertices))


def build_contract(
    traces: Traces,
    departure: float,
    fits: Sequence[EllipseFit],
    window_s: float,
    altitude_margin_m: float,
    time_margin_s: float = 0.0,
    cohorts: Sequence[CohortFits] = (),
    arrival: tuple[float, float, float] | None = None,
    pieces: Mapping[int, Sequence[EllipseFit]] | None = None,
    footprint_margin_m: float = 0.0,
    groups: Sequence[GroupFit] | None = None,
) -> Contract:
    """OVs per window from per-sample fits (see the module docstring).

    ``time_margin_s`` widens each OV's time range on both sides (never before the departure), so
    neighbouring OVs overlap by twice the margin: tolerance for schedule jitter at window boundaries.
    ``cohorts``: per-group ellipses, swept and added to the footprints and ellipses like the fleet's.
    ``arrival`` = (x, y, radius) in metres: the destination pad, a disc added to the footprint of every
    window in which aircraft arrive (the last flyers can overshoot the last waypoint by a few metres
    before they count as arrived, when the ellipse of the few still flying is small).
    ``pieces``: sample index -> ellipses that replace the fleet's there (:func:`fit_pieces`).
    ``footprint_margin_m``: each footprint is buffered by this (navigation error the fleet does not
    model, e.g. the step-phase wobble of a simulator on short legs).
    ``groups``: progress-group ellipses (:func:`fit_progress_groups`); when given they replace the
    fleet's ellipses and pieces: each is swept along its members' motion to the next sample.
    """
    if window_s <= 0:
        raise ValueError("window_s must be > 0")
    t = traces.t
    ellipses = [f.ellipse for f in fits]
    verts = ellipse_vertices(ellipses)
    flying = traces.flying
    pair_hulls = None if groups is not None else _pair_hulls(verts, pieces)
    ovs = []
    end = float(t[-1])
    k = 0
    while k * window_s < end or k == 0:
        lo, hi = k * window_s, min((k + 1) * window_s, end)
        sel = np.flatnonzero((t >= lo - 1e-9) & (t <= hi + 1e-9))
        k += 1
        if len(sel) == 0:
            continue
        extra: list[Ellipse] = []
        if groups is not None:
            mine = [g for g in groups if sel[0] <= g.k <= sel[-1]]
            hulls = [group_hulls(mine)] if mine else []
            extra = [g.fit.ellipse for g in mine]
        elif pair_hulls is not None and len(sel) > 1:  # sel is a run of consecutive samples
            hulls = [pair_hulls[sel[0] : sel[-1]]]
        else:
            hulls = [sweep_hulls(_sample_vertices(verts, sel, pieces))]
        for block in cohorts:
            inwin = (t[block.rows] >= lo - 1e-9) & (t[block.rows] <= hi + 1e-9)
            if inwin.any():
                rows = np.flatnonzero(inwin)
                extra += _sample_ellipses([f.ellipse for f in block.fits], rows, block.pieces)
                cverts = ellipse_vertices([f.ellipse for f in block.fits])
                hulls.append(sweep_hulls(_sample_vertices(cverts, rows, block.pieces)))
        if arrival is not None and not flying[sel].all():
            ax, ay, ar = arrival
            pad = Ellipse(t=float(t[sel[-1]]), mean=(ax, ay), cov=((ar * ar, 0.0), (0.0, ar * ar)), z=1.0)
            hulls.append(sweep_hulls(ellipse_vertices([pad])))
        footprint = _outline(np.concatenate(hulls))
        if footprint_margin_m > 0:  # 4 segments a quarter circle: >= 92 % of the margin everywhere
            grown = footprint.buffer(footprint_margin_m, quad_segs=4)
            footprint = shapely.Polygon(grown.exterior) if grown.geom_type == "Polygon" else _outline([grown])
        alt_lo, alt_hi = altitude_band(traces.alt[sel], altitude_margin_m)
        ovs.append(
            OperationalVolume(
                time_start=departure + max(0.0, lo - time_margin_s),
                time_end=departure + hi + time_margin_s,
                footprint=footprint,
                altitude_lower_m=alt_lo,
                altitude_upper_m=alt_hi,
                ellipses=tuple(
                    sorted(
                        ([] if groups is not None else _sample_ellipses(ellipses, sel, pieces)) + extra,
                        key=lambda e: e.t,
                    )
                ),
            )
        )
        if hi >= end:
            break
    return Contract(tuple(ovs))


def _pair_hulls(verts: np.ndarray, pieces: Mapping[int, Sequence[EllipseFit]] | None) -> np.ndarray:
    """(T - 1,) convex hulls of the polygons of samples k and k + 1 (each sample's pieces, or its one
    ellipse), every pair of the contract in one vectorised call; :func:`sweep_hulls` of a window is
    the run of these pairs inside it (the same points, without the padding of repeated vertices)."""
    if len(verts) < 2:
        return np.empty(0, dtype=object)
    if not pieces:
        return sweep_hulls(verts)
    keys = sorted(int(k) for k in pieces if 0 <= int(k) < len(verts))
    per: list[np.ndarray] = list(verts)
    if keys:
        sizes = [len(pieces[k]) for k in keys]
        flat = ellipse_vertices([f.ellipse for k in keys for f in pieces[k]])
        for k, block in zip(keys, np.split(flat, np.cumsum(sizes)[:-1]), strict=True):
            per[k] = block.reshape(-1, 2)
    counts = np.array([len(v) for v in per])
    coords = np.concatenate([np.concatenate([a, b]) for a, b in zip(per[:-1], per[1:], strict=True)])
    return _hulls(coords, np.repeat(np.arange(len(per) - 1), counts[:-1] + counts[1:]))


def _sample_vertices(
    verts: np.ndarray, sel: np.ndarray, pieces: Mapping[int, Sequence[EllipseFit]] | None
) -> np.ndarray:
    """(len(sel), p n, 2) vertices of the samples ``sel``: each sample's pieces (or its one ellipse),
    padded to the window's most pieces by repeating its first polygon (hulls are unchanged by it)."""
    if not pieces or not any(int(k) in pieces for k in sel):
        return verts[sel]
    per = [
        ellipse_vertices([f.ellipse for f in pieces[int(k)]]).reshape(-1, 2) if int(k) in pieces else verts[k]
        for k in sel
    ]
    width = max(len(v) for v in per)
    return np.stack([np.concatenate([v, np.resize(v, (width - len(v), 2))]) for v in per])


def _sample_ellipses(
    ellipses: Sequence[Ellipse], sel: np.ndarray, pieces: Mapping[int, Sequence[EllipseFit]] | None
) -> list[Ellipse]:
    out: list[Ellipse] = []
    for k in sel:
        if pieces and int(k) in pieces:
            out += [f.ellipse for f in pieces[int(k)]]
        else:
            out.append(ellipses[k])
    return out
