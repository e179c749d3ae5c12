"""Ellipse fitting with Mahalanobis validation and bloating (the paper's section V-B).

Everything is in the airspace's local metric frame (metres), never raw degrees.

For the positions S_t^N at one time sample:

1. split at random into a fit set S^M and a validation set S with ``|S^M| >= 15`` and
   ``|S^M| >= |S|`` (``|S^M| = max(15, ceil(fit_fraction * n))``);
2. mean ``mu`` and covariance ``Sigma`` of S^M; eigen-decomposition ``Sigma = V diag(lambda) V^T``;
   the ellipse axes are ``l = 2 z sqrt(lambda)`` (equation 4) and its rotation
   ``theta = atan2(v[1, 0], v[0, 0])`` of the major-axis eigenvector;
3. ``z = |PPF((1 - x) / 2)| + alpha`` (equation 5). The Mahalanobis *threshold* is the x-th percentile
   of the distances of S^M. We publish the ellipse of radius ``z(alpha) = max(z_0, threshold) + alpha``
   (``z_0`` the PPF term), so it holds at least x of the fit set and is never smaller than the
   normal-theory size, and bloat: ``alpha`` grows in steps of ``alpha_step`` from 0 until at least x of
   the validation set lies within ``z(alpha)``. ``alpha`` never decreases and the ellipse only grows.

Degenerate samples (stated rule): the covariance eigenvalues are floored at ``min_sigma_m**2``, so a
sample with every aircraft on one point (e.g. all arrived) gives a circle of radius
``z * min_sigma_m`` and no matrix is ever singular. With fewer than ``min_fit_points`` points no split
is made: the ellipse is fitted to all of them and its radius is raised to the largest Mahalanobis
distance, so it contains every point.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import norm

from app.domain.volumes import Ellipse


class FittingError(ValueError):
    """Invalid fitting input."""


@dataclass(frozen=True)
class FitSettings:
    """Parameters of the per-sample ellipse fit (x, split, bloating step, minimum sigma in metres)."""

    inclusion: float = 0.995  # x
    fit_fraction: float = 0.5
    min_fit_points: int = 15
    alpha_step: float = 0.05
    min_sigma_m: float = 1.0
    altitude_margin_m: float = 5.0
    time_margin_s: float = 2.0  # OV time ranges widened by this on both sides (contract assembly)
    footprint_margin_m: float = 0.0  # OV footprints buffered by this, metres (contract assembly)
    max_split_depth: int = 2  # bends: a bloated fleet ellipse is halved at most this often (2**d pieces)
    split_z_ratio: float = 1.25  # ... when its z exceeds this x the normal-theory z

    def __post_init__(self) -> None:
        if not 0.5 <= self.inclusion < 1.0:
            raise FittingError("inclusion x must be in [0.5, 1)")
        if not 0.5 <= self.fit_fraction < 1.0:
            raise FittingError("fit_fraction must be in [0.5, 1)")
        if self.min_fit_points < 3:
            raise FittingError("min_fit_points must be >= 3")
        if not (self.alpha_step > 0 and self.min_sigma_m > 0 and self.altitude_margin_m >= 0):
            raise FittingError("alpha_step and min_sigma_m must be > 0, altitude_margin_m >= 0")
        if not 0 <= self.footprint_margin_m <= 100:
            raise FittingError("footprint_margin_m must be in [0, 100]")
        if not 0 <= self.max_split_depth <= 8:
            raise FittingError("max_split_depth must be in [0, 8]")
        if not self.split_z_ratio >= 1.0:
            raise FittingError("split_z_ratio must be >= 1")
        if not 0 <= self.time_margin_s <= 60:
            raise FittingError("time_margin_s must be in [0, 60]")


@dataclass(frozen=True)
class EllipseFit:
    """One fitted ellipse with its fitting record."""

    ellipse: Ellipse
    alpha: float
    threshold: float  # x-th percentile Mahalanobis distance over the fit set
    validation_inclusion: float | None  # share of S within z (None without a validation set)
    n_fit: int
    n_validation: int
    degenerate: bool
    axes_m: tuple[float, float]  # (l_w, l_h) = 2 z sqrt(lambda), major first
    rotation_rad: float


@functools.lru_cache(maxsize=64)
def base_z(inclusion: float) -> float:
    """``|PPF((1 - x) / 2)|`` of the standard normal distribution (cached: scipy's PPF cost 40 % of a
    contract's fitting, asked once per sample for the same x)."""
    return float(abs(norm.ppf((1.0 - inclusion) / 2.0)))


def split_indices(n: int, rng: np.random.Generator, settings: FitSettings) -> tuple[np.ndarray, np.ndarray]:
    """Random (fit, validation) index sets; all points fit (no validation) when n < min_fit_points."""
    if n < settings.min_fit_points:
        return np.arange(n), np.arange(0)
    m = max(settings.min_fit_points, math.ceil(settings.fit_fraction * n))
    perm = rng.permutation(n)
    return np.sort(perm[:m]), np.sort(perm[m:])


def regularised_moments(points: np.ndarray, min_sigma_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, covariance, eigenvalues) with eigenvalues floored at min_sigma_m**2; (n, 2) metres."""
    mean = points.mean(axis=0)
    if len(points) > 1:
        d = points - mean
        cov = d.T @ d / (len(points) - 1)
    else:
        cov = np.zeros((2, 2))
    evals, evecs = np.linalg.eigh(cov)
    evals = np.maximum(evals, min_sigma_m**2)
    cov = (evecs * evals) @ evecs.T
    return mean, 0.5 * (cov + cov.T), evals


def mahalanobis(points: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Mahalanobis distances (equation 7) of (n, 2) points."""
    d = points - mean
    inv = np.linalg.inv(cov)
    return np.sqrt(np.maximum(np.einsum("ni,ij,nj->n", d, inv, d), 0.0))


def bloat_alpha(radius0: float, distances: np.ndarray, inclusion: float, step: float) -> float:
    """Smallest alpha in {0, step, 2 step, ...} with share(distances <= radius0 + alpha) >= inclusion."""
    if len(distances) == 0:
        return 0.0
    k = math.ceil(inclusion * len(distances) - 1e-9)  # points that must be inside
    need = float(np.sort(distances)[k - 1]) if k > 0 else 0.0
    if need <= radius0:
        return 0.0
    alpha = math.ceil((need - radius0) / step - 1e-12) * step
    while radius0 + alpha < need:  # guard against rounding
        alpha += step
    return alpha


def fit_ellipse(
    t: float,
    points: np.ndarray,
    rng: np.random.Generator | None,
    settings: FitSettings,
    split: tuple[np.ndarray, np.ndarray] | None = None,
) -> EllipseFit:
    """The ellipse of one time sample ``t`` (POSIX s) from (n, 2) local positions in metres.

    The random split is drawn from ``rng`` unless ``split`` = (fit indices, validation indices) is given.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise FittingError("a time sample needs at least one finite position")
    if split is None:
        if rng is None:
            raise FittingError("fit_ellipse needs rng or split")
        split = split_indices(len(pts), rng, settings)
    fit_idx, val_idx = split
    fit, val = pts[fit_idx], pts[val_idx]
    mean, cov, evals = regularised_moments(fit, settings.min_sigma_m)
    x = settings.inclusion
    z0 = base_z(x)
    d_fit = mahalanobis(fit, mean, cov)
    threshold = float(np.quantile(d_fit, x))
    degenerate = len(val) == 0
    if degenerate:
        radius = max(z0, float(d_fit.max()))
        alpha, inc = 0.0, None
    else:
        radius = max(z0, threshold)
        d_val = mahalanobis(val, mean, cov)
        alpha = bloat_alpha(radius, d_val, x, settings.alpha_step)
        inc = float(np.mean(d_val <= radius + alpha))
    z = radius + alpha
    evals_all, evecs = np.linalg.eigh(cov)
    major = int(np.argmax(evals_all))
    rotation = float(math.atan2(evecs[1, major], evecs[0, major]))
    axes = (2 * z * math.sqrt(evals_all[major]), 2 * z * math.sqrt(evals_all[1 - major]))
    ell = Ellipse(
        t=float(t),
        mean=(float(mean[0]), float(mean[1])),
        cov=((float(cov[0, 0]), float(cov[0, 1])), (float(cov[1, 0]), float(cov[1, 1]))),
        z=float(z),
    )
    return EllipseFit(
        ell,
        alpha,
        threshold,
        inc,
        len(fit),
        len(val),
        degenerate or evals.min() <= settings.min_sigma_m**2,
        axes,
        rotation,
    )


def fit_ellipses(
    times: np.ndarray, points: np.ndarray, rng: np.random.Generator, settings: FitSettings
) -> list[EllipseFit]:
    """:func:`fit_ellipse` for every sample at once: ``points`` (T, N, 2) metres, ``times`` (T,) POSIX s.

    Vectorised over the samples (the same equations; the splits come from one (T, N) draw of ``rng``).
    With N < ``min_fit_points`` it falls back to the per-sample function.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 3 or pts.shape[2] != 2 or pts.shape[0] != len(times):
        raise FittingError("points must be (T, N, 2) with T = len(times)")
    if not np.all(np.isfinite(pts)):
        raise FittingError("positions must be finite")
    n_t, n = pts.shape[:2]
    if n < settings.min_fit_points:
        return [fit_ellipse(float(t), pts[k], rng, settings) for k, t in enumerate(times)]
    m = max(settings.min_fit_points, math.ceil(settings.fit_fraction * n))
    perm = np.argsort(rng.random((n_t, n)), axis=1, kind="stable")
    fit_idx = np.sort(perm[:, :m], axis=1)
    val_idx = np.sort(perm[:, m:], axis=1)
    fit = np.take_along_axis(pts, fit_idx[:, :, None], axis=1)
    val = np.take_along_axis(pts, val_idx[:, :, None], axis=1)
    mean = fit.mean(axis=1)
    d = fit - mean[:, None, :]
    cov = np.einsum("tni,tnj->tij", d, d) / (m - 1)
    evals, evecs = np.linalg.eigh(cov)
    floored = evals.min(axis=1) < settings.min_sigma_m**2
    evals = np.maximum(evals, settings.min_sigma_m**2)
    cov = np.einsum("tij,tj,tkj->tik", evecs, evals, evecs)
    cov = 0.5 * (cov + np.transpose(cov, (0, 2, 1)))
    inv = np.linalg.inv(cov)
    d_fit = np.sqrt(np.maximum(np.einsum("tni,tij,tnj->tn", d, inv, d), 0.0))
    dv = val - mean[:, None, :]
    d_val = np.sqrt(np.maximum(np.einsum("tni,tij,tnj->tn", dv, inv, dv), 0.0))
    x = settings.inclusion
    z0 = base_z(x)
    threshold = np.quantile(d_fit, x, axis=1)
    radius = np.maximum(z0, threshold)
    step = settings.alpha_step
    if d_val.shape[1]:
        k = math.ceil(x * d_val.shape[1] - 1e-9)
        need = np.partition(d_val, k - 1, axis=1)[:, k - 1]  # the k-th smallest, as sorted
        alpha = np.where(need <= radius, 0.0, np.ceil((need - radius) / step - 1e-12) * step)
        while np.any(radius + alpha < need):
            alpha = np.where(radius + alpha < need, alpha + step, alpha)
        inc = np.mean(d_val <= (radius + alpha)[:, None], axis=1)
    else:
        radius = np.maximum(z0, d_fit.max(axis=1))
        alpha = np.zeros(n_t)
        inc = None
    z = radius + alpha
    ev2, vec2 = np.linalg.eigh(cov)
    # Python floats of every sample at once (the same values as float() of each element).
    t_l, z_l, alpha_l, thr_l = (np.asarray(a, dtype=float).tolist() for a in (times, z, alpha, threshold))
    mean_l, cov_l, ev_l = mean.tolist(), cov.tolist(), ev2.tolist()
    rot_l = np.column_stack([vec2[:, 1, 1], vec2[:, 0, 1]]).tolist()
    inc_l = None if inc is None else inc.tolist()
    deg_l = (floored | (inc is None)).tolist()
    out = []
    for k in range(n_t):
        (c00, c01), (c10, c11) = cov_l[k]
        zk = z_l[k]
        ell = Ellipse(t=t_l[k], mean=(mean_l[k][0], mean_l[k][1]), cov=((c00, c01), (c10, c11)), z=zk)
        axes = (2 * zk * math.sqrt(ev_l[k][1]), 2 * zk * math.sqrt(ev_l[k][0]))
        out.append(
            EllipseFit(
                ell,
                alpha_l[k],
                thr_l[k],
                None if inc_l is None else inc_l[k],
                m,
                n - m,
                deg_l[k],
                axes,
                math.atan2(*rot_l[k]),
            )
        )
    return out


def altitude_band(alts: np.ndarray, margin_m: float) -> tuple[float, float]:
    """(lower, upper) metres: the range of the sampled altitudes widened by ``margin_m`` on both sides."""
    a = np.asarray(alts, dtype=float).ravel()
    a = a[np.isfinite(a)]
    if len(a) == 0:
        raise FittingError("no finite altitudes")
    return float(a.min() - margin_m), float(a.max() + margin_m)
