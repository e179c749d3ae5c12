"""Per-sample ellipses of a contract's traces: the fleet's, its pieces at bends, its cohorts', its
progress groups' (local metres, POSIX seconds).

How they become OVs is :mod:`app.domain.contracts.footprint`'s docstring: at **bends** (a sample whose
fleet ellipse had to be bloated past ``SPLIT_Z_RATIO`` times the normal-theory radius) the fleet's
ellipse is replaced by the ellipses of its halves along the major axis (:func:`fit_pieces`), and a
fleet re-injected as several groups also gets each group's ellipses (:func:`fit_cohorts`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from app.domain.contracts.fitting import EllipseFit, FitSettings, base_z, fit_ellipse, fit_ellipses
from app.domain.contracts.simulation import ARRIVED, SimulationJob, Traces

SPLIT_Z_RATIO = FitSettings.split_z_ratio  # default: a fleet ellipse with z above this x base z is split
MAX_SPLIT_DEPTH = FitSettings.max_split_depth  # default: at most 4 pieces per sample


def fit_samples(traces: Traces, departure: float, settings: FitSettings, seed: int) -> list[EllipseFit]:
    """One ellipse per time sample (POSIX time departure + t), seeded random splits.

    Samples where some aircraft have arrived are fitted to the flying aircraft only (parked ones sit on
    one point and would shrink the ellipse of the others); with none flying, to the parked ones.
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**63), 0x5EED]))
    points = np.stack([traces.x, traces.y], axis=-1)
    times = departure + traces.t
    flying = traces.flying
    mixed = ~flying.all(axis=1) & flying.any(axis=1)
    fits = fit_ellipses(times, points, rng, settings)
    for k in np.flatnonzero(mixed):
        fits[k] = fit_ellipse(float(times[k]), points[k, flying[k]], rng, settings)
    return fits


def _splittable(n: int, settings: FitSettings) -> bool:
    """Whether a group of ``n`` aircraft can be halved at a bend: only a fit with a validation set (more
    than ``min_fit_points`` points) is bloated; halves too small for one are fitted to all their points."""
    return n > settings.min_fit_points


def _split_fit(
    t: float,
    pts: np.ndarray,
    rng: np.random.Generator,
    settings: FitSettings,
    depth: int,
    fit: EllipseFit | None = None,
) -> list[EllipseFit]:
    """The ellipses of ``pts`` (n, 2) metres at ``t``: ``fit`` (fitted here when None), or while it is
    bloated the pieces of its halves along its major axis, down to ``max_split_depth``."""
    fit = fit_ellipse(t, pts, rng, settings) if fit is None else fit
    limit = settings.split_z_ratio * base_z(settings.inclusion)
    if depth >= settings.max_split_depth or fit.ellipse.z <= limit or not _splittable(len(pts), settings):
        return [fit]
    axis = np.array([np.cos(fit.rotation_rad), np.sin(fit.rotation_rad)])
    order = np.argsort(pts @ axis, kind="stable")
    half = len(pts) // 2
    return _split_fit(t, pts[order[:half]], rng, settings, depth + 1) + _split_fit(
        t, pts[order[half:]], rng, settings, depth + 1
    )


def fit_pieces(
    traces: Traces, departure: float, fits: Sequence[EllipseFit], settings: FitSettings, seed: int
) -> dict[int, tuple[EllipseFit, ...]]:
    """Sample index -> the ellipses replacing a bloated fleet ellipse there (module docstring: bends).

    Only flying aircraft are split; a sample keeps its fleet ellipse unless the pieces' areas add up
    to less than its area.
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**63), 0xB3D5]))
    out: dict[int, tuple[EllipseFit, ...]] = {}
    flying = traces.flying
    limit = settings.split_z_ratio * base_z(settings.inclusion)
    for k, f in enumerate(fits):
        if f.ellipse.z <= limit:  # not bloated: _unbend's first test, before gathering the points
            continue
        fly = flying[k]
        pieces = _unbend(f, np.column_stack([traces.x[k, fly], traces.y[k, fly]]), rng, settings)
        if pieces is not None:
            out[k] = pieces
    return out


def _unbend(
    fit: EllipseFit, pts: np.ndarray, rng: np.random.Generator, settings: FitSettings
) -> tuple[EllipseFit, ...] | None:
    """The pieces replacing ``fit``, the ellipse of the (n, 2) positions ``pts`` (metres), when it is
    bloated past the split ratio and its pieces' areas add up to less; else None."""
    limit = settings.split_z_ratio * base_z(settings.inclusion)
    if fit.ellipse.z <= limit or not _splittable(len(pts), settings):
        return None
    pieces = _split_fit(fit.ellipse.t, pts, rng, settings, 0, fit)  # halves along its own axis
    if len(pieces) > 1 and sum(p.ellipse.area() for p in pieces) < fit.ellipse.area():
        return tuple(pieces)
    return None


@dataclass(frozen=True, eq=False)
class CohortFits:
    """Ellipses of one re-injection group (cohort) over the samples ``rows`` of one chunk; ``pieces``:
    position in ``rows`` -> the ellipses replacing a bloated one there (module docstring: bends)."""

    rows: np.ndarray
    fits: tuple[EllipseFit, ...]
    pieces: Mapping[int, tuple[EllipseFit, ...]] = field(default_factory=dict)


def fit_cohorts(traces: Traces, departure: float, settings: FitSettings, seed: int) -> list[CohortFits]:
    """Per-cohort ellipses for every chunk whose fleet was re-injected as more than one group.

    When a chunk boundary falls while the fleet straddles a waypoint, the groups are spawned around
    their own centroids and the fleet is bimodal along track; one ellipse then puts a small group at
    its narrow tip. Each group's own ellipse (fitted like the fleet's; the stated rules for fewer than
    15 points) covers it, a bloated one replaced by pieces as the fleet's (:func:`fit_pieces`). Arrived
    aircraft are left out.
    """
    if traces.cohort is None:
        return []
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**63), 0xC0407]))
    split_rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**63), 0xC0B3D5]))
    out = []
    times = departure + traces.t
    for c in np.unique(traces.chunk):
        rows = np.flatnonzero(traces.chunk == c)
        labels = traces.cohort[rows[-1]]
        groups = [g for g in np.unique(labels) if g != ARRIVED]
        if len(groups) < 2:
            continue
        for g in groups:
            members = np.flatnonzero(labels == g)
            fly = traces.flying[np.ix_(rows, members)]
            pts = np.stack([traces.x[np.ix_(rows, members)], traces.y[np.ix_(rows, members)]], axis=-1)
            keep = fly.any(axis=1)
            if not keep.any():
                continue
            r = rows[keep]
            if fly[keep].all():
                fits = fit_ellipses(times[r], pts[keep], rng, settings)
            else:
                fits = [
                    fit_ellipse(float(times[rr]), pts[i][fly[i]], rng, settings)
                    for i, rr in zip(np.flatnonzero(keep), r, strict=True)
                ]
            pieces = {}
            for j, (i, f) in enumerate(zip(np.flatnonzero(keep), fits, strict=True)):
                split = _unbend(f, pts[i][fly[i]], split_rng, settings)
                if split is not None:
                    pieces[j] = split
            out.append(CohortFits(r, tuple(fits), pieces))
    return out


@dataclass(frozen=True, eq=False)
class GroupFit:
    """One progress group at one sample: its ellipse and the members' mean displacement (m) to the next
    sample (zero at the last), which the footprint sweeps it along."""

    k: int
    fit: EllipseFit
    shift: tuple[float, float]


def fit_progress_groups(
    traces: Traces, job: SimulationJob, departure: float, settings: FitSettings, seed: int, group_size: int
) -> list[GroupFit]:
    """Ellipses of the fleet cut into groups of ~``group_size`` aircraft by along-route progress.

    At each sample the flying aircraft are ranked by their progress along the route
    (:meth:`SimulationJob.progress`) and cut into ``max(1, n // group_size)`` runs of consecutive ranks,
    neighbours sharing their boundary aircraft; each run is fitted like the fleet (the stated fit,
    bloating included). A fleet strung out along a curved route (free flight: 4 m/s of speed spread
    string it out by 240 m a minute) is then covered by a chain of small ellipses that follows the
    route, instead of one ellipse (or a few halves) spanning its bends.
    """
    if group_size < 2:
        raise ValueError("group_size must be >= 2")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) % (2**63), 0x6A0F]))
    times = departure + traces.t
    pts = np.stack([traces.x, traces.y], axis=-1)
    flying = traces.flying
    n_all = pts.shape[1]
    out: list[GroupFit] = []
    full = np.flatnonzero(flying.all(axis=1))
    if len(full):
        prog = np.stack([job.progress(pts[k], traces.active[k]) for k in full])
        order = np.argsort(prog, axis=1, kind="stable")
        for lo, hi in _group_bounds(n_all, group_size):
            members = order[:, lo : hi + 1]  # (K, m)
            gp = np.take_along_axis(pts[full], members[:, :, None], axis=1)
            fits = fit_ellipses(times[full], gp, rng, settings)
            nxt = np.minimum(full + 1, len(traces.t) - 1)
            gq = np.take_along_axis(pts[nxt], members[:, :, None], axis=1)
            shift = (gq - gp).mean(axis=1)
            out += [
                GroupFit(int(k), f, (float(d[0]), float(d[1])))
                for k, f, d in zip(full, fits, shift, strict=True)
            ]
    for k in np.flatnonzero(~flying.all(axis=1)):
        fly = np.flatnonzero(flying[k]) if flying[k].any() else np.arange(n_all)
        prog = job.progress(pts[k, fly], traces.active[k, fly])
        ranked = fly[np.argsort(prog, kind="stable")]
        k_next = min(int(k) + 1, len(traces.t) - 1)
        for lo, hi in _group_bounds(len(ranked), group_size):
            m = ranked[lo : hi + 1]
            f = fit_ellipse(float(times[k]), pts[k, m], rng, settings)
            d = (pts[k_next, m] - pts[k, m]).mean(axis=0)
            out.append(GroupFit(int(k), f, (float(d[0]), float(d[1]))))
    out.sort(key=lambda g: g.k)
    return out


def _group_bounds(n: int, group_size: int) -> list[tuple[int, int]]:
    """Rank ranges [lo, hi] (inclusive) of ``max(1, n // group_size)`` runs; neighbours share hi/lo."""
    g = max(1, n // group_size)
    cuts = np.round(np.linspace(0, n - 1, g + 1)).astype(int)
    return [(int(cuts[i]), int(cuts[i + 1])) for i in range(g)]
