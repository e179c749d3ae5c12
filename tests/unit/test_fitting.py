"""Ellipse fitting (section V-B): inclusion, bloating, degenerate samples, the batched fit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.domain.contracts.fitting import (
    FitSettings,
    FittingError,
    altitude_band,
    base_z,
    bloat_alpha,
    fit_ellipse,
    fit_ellipses,
    mahalanobis,
    split_indices,
)


def _gauss(n: int, seed: int = 0, sx: float = 40.0, sy: float = 10.0, angle: float = 0.5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.normal(0.0, 1.0, (n, 2)) * [sx, sy]
    c, s = math.cos(angle), math.sin(angle)
    return p @ np.array([[c, s], [-s, c]]) + [1000.0, -500.0]


def test_base_z_is_the_two_sided_normal_quantile() -> None:
    assert base_z(0.95) == pytest.approx(1.959964, abs=1e-6)
    assert base_z(0.99) == pytest.approx(2.575829, abs=1e-6)


def test_split_keeps_at_least_15_and_half_for_fitting() -> None:
    rng = np.random.default_rng(1)
    s = FitSettings()
    for n in (15, 16, 29, 30, 31, 100, 101):
        fit, val = split_indices(n, rng, s)
        assert len(fit) >= 15 and len(fit) >= len(val)
        assert sorted(np.concatenate([fit, val]).tolist()) == list(range(n))
    fit, val = split_indices(10, rng, s)
    assert len(fit) == 10 and len(val) == 0


@pytest.mark.parametrize("x", [0.9, 0.95, 0.99, 0.995])
def test_ellipse_contains_the_chosen_share_of_validation_points(x: float) -> None:
    pts = _gauss(400, seed=3)
    fs = FitSettings(inclusion=x)
    fit_idx, val_idx = split_indices(len(pts), np.random.default_rng(7), fs)
    f = fit_ellipse(0.0, pts, None, fs, split=(fit_idx, val_idx))
    inside = f.ellipse.contains(pts[val_idx])
    assert inside.mean() >= x
    assert f.validation_inclusion == pytest.approx(inside.mean())
    # and at least x of the fit set (the threshold is the x-th percentile of the fit distances)
    assert f.ellipse.contains(pts[fit_idx]).mean() >= x - 1.0 / len(fit_idx)
    assert f.ellipse.z >= base_z(x)


def test_bloating_only_grows_and_is_the_smallest_step() -> None:
    d = np.array([0.5, 1.0, 2.0, 3.0, 4.4])
    a = bloat_alpha(2.0, d, 0.8, 0.05)
    assert a > 0 and np.mean(d <= 2.0 + a) >= 0.8
    assert np.mean(d <= 2.0 + a - 0.05) < 0.8  # one step less would not do
    assert bloat_alpha(5.0, d, 0.8, 0.05) == 0.0  # never shrinks below the base radius
    # heavy-tailed validation data: the fit bloats, and the bloated ellipse contains the unbloated one
    rng = np.random.default_rng(5)
    fit = rng.normal(0, 10.0, (50, 2))
    val = rng.standard_t(1.5, (50, 2)) * 10.0
    pts = np.vstack([fit, val])
    fs = FitSettings(inclusion=0.95)
    f = fit_ellipse(0.0, pts, None, fs, split=(np.arange(50), np.arange(50, 100)))
    assert f.alpha > 0
    assert f.ellipse.z == pytest.approx(max(base_z(0.95), f.threshold) + f.alpha)
    unbloated = max(base_z(0.95), f.threshold)
    d_val = mahalanobis(val, np.array(f.ellipse.mean), f.ellipse.cov_array)
    assert np.mean(d_val <= unbloated) < 0.95 <= np.mean(d_val <= f.ellipse.z)


def test_axes_and_rotation_follow_the_eigen_decomposition() -> None:
    pts = _gauss(2000, seed=11, sx=50.0, sy=5.0, angle=math.radians(30))
    f = fit_ellipse(0.0, pts, np.random.default_rng(0), FitSettings())
    lam = np.linalg.eigvalsh(f.ellipse.cov_array)
    assert f.axes_m[0] == pytest.approx(2 * f.ellipse.z * math.sqrt(lam[1]))
    assert f.axes_m[1] == pytest.approx(2 * f.ellipse.z * math.sqrt(lam[0]))
    rot = (f.rotation_rad - math.radians(30) + math.pi / 2) % math.pi - math.pi / 2
    assert abs(rot) < math.radians(2)
    assert f.ellipse.mean[0] == pytest.approx(1000.0, abs=3.0)


def test_all_points_on_one_spot_give_a_minimum_sigma_circle() -> None:
    pts = np.tile([[250.0, -40.0]], (100, 1))
    fs = FitSettings(min_sigma_m=1.5)
    f = fit_ellipse(5.0, pts, np.random.default_rng(0), fs)
    assert f.degenerate
    np.testing.assert_allclose(f.ellipse.cov_array, np.eye(2) * 1.5**2, atol=1e-9)
    assert f.ellipse.contains(pts).all()
    major, minor, _ = f.ellipse.semi_axes()
    assert major == pytest.approx(minor) == pytest.approx(f.ellipse.z * 1.5)


@pytest.mark.parametrize("n", [1, 2, 5, 14])
def test_fewer_than_15_points_are_all_contained(n: int) -> None:
    rng = np.random.default_rng(n)
    pts = rng.normal(0, 20.0, (n, 2))
    f = fit_ellipse(0.0, pts, rng, FitSettings())
    assert f.degenerate and f.n_validation == 0 and f.validation_inclusion is None
    assert f.ellipse.contains(pts).all()


def test_collinear_points_do_not_make_a_singular_matrix() -> None:
    pts = np.column_stack([np.linspace(0, 100, 60), np.zeros(60)])
    f = fit_ellipse(0.0, pts, np.random.default_rng(0), FitSettings())
    assert np.all(np.isfinite(f.ellipse.cov_array))
    assert np.linalg.eigvalsh(f.ellipse.cov_array).min() == pytest.approx(1.0)


def test_bad_input_is_rejected() -> None:
    with pytest.raises(FittingError):
        fit_ellipse(0.0, np.zeros((0, 2)), np.random.default_rng(0), FitSettings())
    with pytest.raises(FittingError):
        fit_ellipse(0.0, np.array([[np.nan, 0.0]] * 20), np.random.default_rng(0), FitSettings())
    with pytest.raises(FittingError):
        FitSettings(inclusion=1.0)


def test_batched_fit_matches_the_per_sample_fit_and_is_reproducible() -> None:
    pts = np.stack([_gauss(100, seed=s) + [15.0 * s, 0.0] for s in range(40)])
    pts[7] = pts[7, :1]  # one degenerate sample: every aircraft on one point
    times = 1.8e9 + np.arange(40.0)
    fs = FitSettings()
    a = fit_ellipses(times, pts, np.random.default_rng(9), fs)
    b = fit_ellipses(times, pts, np.random.default_rng(9), fs)
    assert [f.ellipse for f in a] == [f.ellipse for f in b]  # bit for bit
    # the same splits through the per-sample function give the same ellipses
    perm = np.argsort(np.random.default_rng(9).random((40, 100)), axis=1, kind="stable")
    for k in (0, 7, 23):
        split = (np.sort(perm[k, :50]), np.sort(perm[k, 50:]))
        one = fit_ellipse(times[k], pts[k], None, fs, split=split)
        np.testing.assert_allclose(one.ellipse.mean, a[k].ellipse.mean, rtol=0, atol=1e-9)
        np.testing.assert_allclose(one.ellipse.cov, a[k].ellipse.cov, rtol=1e-12, atol=1e-9)
        assert one.ellipse.z == pytest.approx(a[k].ellipse.z, abs=1e-12)
        assert one.alpha == pytest.approx(a[k].alpha)
    assert a[7].degenerate


def test_altitude_band_adds_the_margin() -> None:
    assert altitude_band(np.array([[120.0, 121.0], [119.5, 120.0]]), 5.0) == (114.5, 126.0)
    with pytest.raises(FittingError):
        altitude_band(np.array([np.nan]), 5.0)
