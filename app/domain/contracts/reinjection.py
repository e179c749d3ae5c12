"""The Monte-Carlo plan of section V-A: the initial fleet, the re-injections, schedule keeping.

The exact rules (largest-remainder allocation, the schedule anchor, stratified draws, the
``resample`` and ``none`` modes) are stated in :mod:`app.domain.contracts.simulation`'s docstring;
positions in local metres, times in seconds since departure, speeds in m/s.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from app.domain.contracts.simulation import ARRIVED, FleetState, MonteCarloSettings, SimulationJob


def job_rng(settings: MonteCarloSettings) -> np.random.Generator:
    """The random stream of one job (initial fleet, then every re-injection, in order)."""
    return np.random.default_rng(np.random.SeedSequence(int(settings.seed)))


def _disc(rng: np.random.Generator, n: int, radius: float, stratified: bool = True) -> np.ndarray:
    """n points uniform in a disc of the given radius (metres), (n, 2), by stratified sampling
    (``stratified=False``: plain iid draws).

    A sunflower (Vogel) lattice with radial strata ``r_i = R sqrt((i + u_i) / n)``, golden-angle
    spacing and a random rotation, in random order: each point is uniform on the disc, and even a
    small group covers the whole disc (plain draws leave a group of 8 on one side half the time).
    """
    if n <= 0:
        return np.zeros((0, 2))
    if not stratified:
        r = radius * np.sqrt(rng.random(n))
        th = rng.random(n) * 2.0 * np.pi
        return np.column_stack([r * np.cos(th), r * np.sin(th)])
    i = rng.permutation(n)
    r = radius * np.sqrt((i + rng.random(n)) / n)
    th = rng.random() * 2.0 * np.pi + i * np.pi * (3.0 - np.sqrt(5.0))
    return np.column_stack([r * np.cos(th), r * np.sin(th)])


def draw_speeds(job: SimulationJob, rng: np.random.Generator, n: int) -> np.ndarray:
    """n speeds (m/s), uniform on the job's speed range by stratified sampling, plus any speed noise.

    One draw per 1/n quantile bin, shuffled: each speed is still uniform on [lo, hi], but the fleet's
    mean speed equals the range's mean to within (hi - lo) / n. Plain draws would make the fleet
    centroid (and so every re-injected fleet) random-walk along track by ~7 m per 60-s chunk.
    """
    lo, hi = job.settings.speed_bounds(job.cruise_speed_mps)
    u = (rng.permutation(n) + rng.random(n)) / n if job.settings.stratified else rng.random(n)
    v = lo + (hi - lo) * u
    if job.settings.speed_noise_mps > 0:
        v = v + rng.normal(0.0, job.settings.speed_noise_mps, n)
    return np.maximum(v, 0.5)


def initial_fleet(job: SimulationJob, rng: np.random.Generator) -> FleetState:
    """N aircraft uniform in the initial-uncertainty disc around waypoint 0, flying to waypoint 1."""
    s = job.settings
    n = s.aircraft
    xy = job.waypoints_xy[0] + _disc(rng, n, s.initial_radius_m, s.stratified)
    if s.position_noise_m > 0:
        xy = xy + rng.normal(0.0, s.position_noise_m, (n, 2))
    return FleetState(xy, np.ones(n, dtype=np.int64), draw_speeds(job, rng, n))


def allocate(counts: ArrayLike, n_new: int) -> np.ndarray:
    """Largest-remainder allocation of ``n_new`` in proportion to ``counts`` (ties: lower index first)."""
    c = np.asarray(counts, dtype=np.int64)
    total = int(c.sum())
    if total == 0:
        return np.zeros_like(c)
    exact = c * n_new / total
    base = np.floor(exact).astype(np.int64)
    rest = n_new - int(base.sum())
    order = np.lexsort((np.arange(len(c)), -(exact - base)))
    base[order[:rest]] += 1
    return base


def schedule_shift(job: SimulationJob, state: FleetState, time_s: float | None) -> float:
    """The anchor ``delta`` (m) of the re-injection at ``time_s`` s after departure (module docstring)."""
    if time_s is None or not job.settings.anchored or np.any(state.active == ARRIVED):
        return 0.0
    target = job.schedule_m(time_s)
    if target >= job.length_m:
        return 0.0
    return float(target - job.progress(state.xy, state.active).mean())


def reinject(
    job: SimulationJob,
    state: FleetState,
    rng: np.random.Generator,
    n_new: int | None = None,
    time_s: float | None = None,
) -> FleetState:
    """The new fleet of the next chunk, re-injected at ``time_s`` s after departure (module docstring).

    Without ``time_s`` there is no schedule anchor (groups re-centred on their own centroids).
    """
    s = job.settings
    n_new = state.size if n_new is None else int(n_new)
    if s.reinjection == "none":
        return state
    if s.reinjection == "resample":
        return resample(job, state, rng, n_new)
    delta = schedule_shift(job, state, time_s)
    groups, counts = np.unique(state.active, return_counts=True)
    alloc = allocate(counts, n_new)
    xy_out, act_out = [], []
    last = job.waypoints_xy[-1]
    for g, m in zip(groups, alloc, strict=True):
        if m == 0:
            continue
        if g == ARRIVED:
            xy_out.append(np.repeat(last[None, :], m, axis=0))
            act_out.append(np.full(m, ARRIVED))
            continue
        members = np.flatnonzero(state.active == g)
        start = job.waypoints_xy[g - 1]
        u = job.leg_u[g - 1]
        nrm = np.array([-u[1], u[0]])
        centre = state.xy[members].mean(axis=0)
        xy = centre + _disc(rng, m, s.reinjection_radius_m)
        if s.position_noise_m > 0:
            xy = xy + rng.normal(0.0, s.position_noise_m, (m, 2))
        rel = xy - start
        along = np.clip(rel @ u + delta, 0.0, max(0.0, job.leg_len[g - 1] - 1.0))
        cross = rel @ nrm
        xy = start + along[:, None] * u + cross[:, None] * nrm
        xy_out.append(xy)
        act_out.append(np.full(m, g))
    xy = np.concatenate(xy_out)
    active = np.concatenate(act_out).astype(np.int64)
    return FleetState(xy, active, draw_speeds(job, rng, len(active)))


def resample(job: SimulationJob, state: FleetState, rng: np.random.Generator, n_new: int) -> FleetState:
    """Re-injection that keeps the fleet's own distribution (``reinjection="resample"``).

    The new fleet is the old one (every aircraft once when ``n_new`` equals the fleet size, else a draw
    of ``n_new`` with replacement), each flying aircraft moved by a uniform draw in the re-injection
    disc (plus any position noise), its along-track coordinate clipped to ``[0, L_w - 1 m]`` of its leg,
    and **keeping its own speed**: the along-track spread of free flight keeps growing as it does for a
    real fleet, and each re-injection adds the position uncertainty on top. Arrived aircraft stay.
    """
    s = job.settings
    idx = np.arange(state.size) if n_new == state.size else rng.integers(0, state.size, n_new)
    xy = state.xy[idx].copy()
    active = state.active[idx].copy()
    speed = state.speed[idx].copy()
    fly = np.flatnonzero(active != ARRIVED)
    jitter = _disc(rng, len(fly), s.reinjection_radius_m, s.stratified)
    if s.position_noise_m > 0:
        jitter = jitter + rng.normal(0.0, s.position_noise_m, (len(fly), 2))
    leg = active[fly] - 1
    start = job.waypoints_xy[leg]
    u = job.leg_u[leg]
    nrm = np.column_stack([-u[:, 1], u[:, 0]])
    rel = xy[fly] + jitter - start
    along = np.clip(np.einsum("ij,ij->i", rel, u), 0.0, np.maximum(0.0, job.leg_len[leg] - 1.0))
    cross = np.einsum("ij,ij->i", rel, nrm)
    xy[fly] = start + along[:, None] * u + cross[:, None] * nrm
    xy[active == ARRIVED] = job.waypoints_xy[-1]
    return FleetState(xy, active, speed)


def schedule_speeds(job: SimulationJob, state: FleetState, time_s: float) -> np.ndarray:
    """Schedule keeping: speed commands (m/s) of a continuous fleet at ``time_s`` s after departure.

    ``state.speed`` is each aircraft's own speed; the command adds ``(cruise x t - progress) / tau``
    clipped to ``+-schedule_max_mps`` (``schedule_keeping_tau_s``), so a steady speed error ``e`` leaves
    an along-track lag of ``e tau``. Without schedule keeping (tau None) the own speeds are returned.
    """
    s = job.settings
    if s.schedule_keeping_tau_s is None:
        return state.speed.copy()
    behind = job.schedule_m(time_s) - job.progress(state.xy, state.active)
    corr = np.clip(behind / s.schedule_keeping_tau_s, -s.schedule_max_mps, s.schedule_max_mps)
    return np.maximum(state.speed + corr, 0.5)
