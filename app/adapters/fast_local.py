"""WGS84 -> local metres by a fitted polynomial: the BlueSky engine's fast path for its traces."""

from __future__ import annotations

import numpy as np

from app.domain.geo import LocalFrame


class FastLocal:
    """WGS84 lon/lat -> the frame's local metres, ~10x faster than pyproj for many points.

    A degree-5 polynomial in (lon - lon0, lat - lat0) fitted once per frame to the frame's own pyproj
    projection on a 41 x 41 grid within +-0.3 deg (~+-33 km); at construction it is checked on an offset
    67 x 67 grid (measured: 2.6e-9 m worst error) and disabled above 1 mm. Points outside the box go
    through pyproj. Measured on 100 000 points: 0.05 s against pyproj's 0.34 s (a contract's traces
    are ~70 000-90 000 points).
    """

    HALF_DEG = 0.3
    DEG = 5

    def __init__(self, frame: LocalFrame) -> None:
        self.frame = frame
        g = np.linspace(-self.HALF_DEG, self.HALF_DEG, 41)
        dl, dp = (a.ravel() for a in np.meshgrid(g, g))
        x, y = frame.to_local(frame.lon0 + dl, frame.lat0 + dp)
        basis = self._basis(dl, dp)
        self.cx = np.linalg.lstsq(basis, np.asarray(x), rcond=None)[0]
        self.cy = np.linalg.lstsq(basis, np.asarray(y), rcond=None)[0]
        v = np.linspace(-self.HALF_DEG, self.HALF_DEG, 67) * 0.999 + 0.0007
        vl, vp = (a.ravel() for a in np.meshgrid(v, v))
        xv, yv = frame.to_local(frame.lon0 + vl, frame.lat0 + vp)
        ex, ey = self._eval(vl, vp)
        err = max(float(np.abs(ex - xv).max()), float(np.abs(ey - yv).max()))
        self.ok = err < 1e-3

    def _basis(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        pa = [np.ones_like(a)]
        pb = [np.ones_like(b)]
        for _ in range(self.DEG):
            pa.append(pa[-1] * a)
            pb.append(pb[-1] * b)
        return np.column_stack([pa[i] * pb[j] for i in range(self.DEG + 1) for j in range(self.DEG + 1 - i)])

    def _eval(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Horner evaluation of both polynomials (same term order as :meth:`_basis`)."""
        x = np.zeros_like(a)
        y = np.zeros_like(a)
        k = 0
        terms = []
        for i in range(self.DEG + 1):
            terms.append((k, self.DEG + 1 - i))
            k += self.DEG + 1 - i
        for i in range(self.DEG, -1, -1):  # x = sum_i a^i q_i(b), q_i by Horner in b
            start, n = terms[i]
            qx = np.full_like(b, self.cx[start + n - 1])
            qy = np.full_like(b, self.cy[start + n - 1])
            for j in range(n - 2, -1, -1):
                qx = qx * b + self.cx[start + j]
                qy = qy * b + self.cy[start + j]
            x = x * a + qx
            y = y * a + qy
        return x, y

    def to_local(self, lon: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lon = np.asarray(lon, dtype=float).ravel()
        lat = np.asarray(lat, dtype=float).ravel()
        if not self.ok:
            x, y = self.frame.to_local(lon, lat)
            return np.asarray(x), np.asarray(y)
        dl, dp = lon - self.frame.lon0, lat - self.frame.lat0
        inside = (np.abs(dl) <= self.HALF_DEG) & (np.abs(dp) <= self.HALF_DEG)
        x = np.empty(len(lon))
        y = np.empty(len(lon))
        if inside.any():
            x[inside], y[inside] = self._eval(dl[inside], dp[inside])
        if not inside.all():
            xo, yo = self.frame.to_local(lon[~inside], lat[~inside])
            x[~inside], y[~inside] = xo, yo
        return x, y
