"""Generate ``scenarios/metro.geojson``: a synthetic metro of about 40 x 40 km (deterministic).

Run: ``python scenarios/make_metro.py [--output scenarios/metro.geojson] [--seed 22]``

A made-up location in the mid-Atlantic (like the demo city). The shapes are laid out in a local frame
(metres, x east, y north) around the centre and converted to WGS84 lon/lat by the project's own
:class:`~app.domain.geo.LocalFrame`:

* irregular operational bounds: a 40 x 40 km square with a bay cut into the east coast, a notch in the
  south-west and a peninsula in the north-east;
* two airports, each a runway strip with an approach funnel widening out from both ends (concave);
* a downtown core: a 5 x 5 grid of 420-m blocks with 280-m streets, minus three plazas;
* stadiums (octagons), prisons (L, U and H shapes), a power plant (T), a harbour (C), a park (ring
  segment);
* 60 vertiports placed by a seeded rejection sampler: at least 250 m from every NFZ and from the bounds,
  at least 1.6 km apart (800 m downtown, where six sit on street crossings), each with
  ``PADS_PER_VERTIPORT`` pads spread ``PAD_SPACING_M`` apart (so that flights on different pads keep
  the separation): a 4 x 4 grid where it keeps the clearance from every NFZ, else two rows of eight
  along the street (downtown), else one row.

The same seed gives the same file byte for byte.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from shapely.geometry import Point, Polygon
from shapely.geometry.polygon import orient

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.domain.geo import LocalFrame  # noqa: E402
from app.domain.pads import pad_layout  # noqa: E402


def pad_columns(pt: Point, bounds: Polygon, zones: list[Polygon]) -> int:
    """The first layout of ``PAD_COLUMNS`` whose every pad keeps the clearance from the NFZs and bounds."""
    edge = bounds.exterior
    for cols in PAD_COLUMNS:
        places = [Point(p) for p in pad_layout((pt.x, pt.y), PADS_PER_VERTIPORT, PAD_SPACING_M, cols)]
        if all(
            bounds.contains(q)
            and edge.distance(q) >= NFZ_CLEARANCE_M
            and all(z.distance(q) >= NFZ_CLEARANCE_M for z in zones)
            for q in places
        ):
            return cols
    raise RuntimeError(f"no pad layout fits at ({pt.x:.0f}, {pt.y:.0f})")


LON0, LAT0 = -33.0, 38.5  # centre of the made-up metro (open ocean)
HALF = 20_000.0  # metres: the square is 40 x 40 km
VP_CLEARANCE_M = 250.0  # vertiports keep this far from every NFZ and from the bounds
# Pads (FATOs) per vertiport, sized for the metro's demand: 10,000 flights an hour between 60 vertiports
# is about 0.046 departures and 0.046 arrivals a second at each; at the service's default movement time
# (90 s a departure; an arrival holds its pad over its arrival band plus 90 s, about 140 s) that keeps
# about 11 pads busy on average, and 16 leave room for the peaks (the scheduler shifts the rest).
PADS_PER_VERTIPORT = 16
# Pads 120 m apart: two flights on neighbouring pads keep the planner's separation (the 54-m corridor
# half-width on each side, 108 m) with room to spare.
PAD_SPACING_M = 120.0
PAD_COLUMNS = (4, 8, 16)  # layouts tried in order: 4 x 4, 2 x 8, 1 x 16
NFZ_CLEARANCE_M = 50.0  # the service's default clearance, which every pad's place must keep
VP_SPACING_M = 1_600.0


def rect(cx: float, cy: float, w: float, h: float, angle_deg: float = 0.0) -> Polygon:
    """A w x h rectangle centred on (cx, cy), rotated by angle_deg (metres, degrees)."""
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    pts = [(-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2)]
    return Polygon([(cx + x * c - y * s, cy + x * s + y * c) for x, y in pts])


def transform(pts: list[tuple[float, float]], cx: float, cy: float, angle_deg: float) -> Polygon:
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    return Polygon([(cx + x * c - y * s, cy + x * s + y * c) for x, y in pts])


def airport(cx: float, cy: float, angle_deg: float, runway_m: float = 3_200.0) -> Polygon:
    """A runway strip (runway_m x 600 m) with an approach funnel at both ends: each funnel runs 3 km out
    and widens from 600 m to 1.8 km (a bow-tie, concave at the four waist corners)."""
    r, w, funnel, mouth = runway_m / 2, 300.0, 3_000.0, 900.0
    pts = [
        (-r - funnel, -mouth),
        (-r, -w),
        (r, -w),
        (r + funnel, -mouth),
        (r + funnel, mouth),
        (r, w),
        (-r, w),
        (-r - funnel, mouth),
    ]
    return transform(pts, cx, cy, angle_deg)


def octagon(cx: float, cy: float, rx: float, ry: float) -> Polygon:
    """A stadium: an octagon of semi-axes rx, ry (metres)."""
    return Polygon(
        [(cx + rx * math.cos(k * math.pi / 4), cy + ry * math.sin(k * math.pi / 4)) for k in range(8)]
    )


def l_shape(cx: float, cy: float, a: float, t: float, angle_deg: float) -> Polygon:
    return transform([(0, 0), (a, 0), (a, t), (t, t), (t, a), (0, a)], cx, cy, angle_deg)


def u_shape(cx: float, cy: float, w: float, h: float, t: float, angle_deg: float) -> Polygon:
    pts = [(0, 0), (w, 0), (w, h), (w - t, h), (w - t, t), (t, t), (t, h), (0, h)]
    return transform(pts, cx, cy, angle_deg)


def h_shape(cx: float, cy: float, w: float, h: float, t: float, angle_deg: float) -> Polygon:
    m0, m1 = h / 2 - t / 2, h / 2 + t / 2
    pts = [
        (0, 0), (t, 0), (t, m0), (w - t, m0), (w - t, 0), (w, 0),
        (w, h), (w - t, h), (w - t, m1), (t, m1), (t, h), (0, h),
    ]  # fmt: skip
    return transform(pts, cx, cy, angle_deg)


def t_shape(cx: float, cy: float, w: float, h: float, t: float, angle_deg: float) -> Polygon:
    a = w / 2 - t / 2
    pts = [(a, 0), (a + t, 0), (a + t, h - t), (w, h - t), (w, h), (0, h), (0, h - t), (a, h - t)]
    return transform(pts, cx, cy, angle_deg)


def c_shape(cx: float, cy: float, r_out: float, r_in: float, gap_deg: float, angle_deg: float) -> Polygon:
    """An annulus sector (a C) opening towards angle_deg with a gap of gap_deg."""
    g = math.radians(gap_deg) / 2
    a0 = math.radians(angle_deg)
    arc = np.linspace(a0 + g, a0 + 2 * math.pi - g, 14)
    outer = [(cx + r_out * math.cos(t), cy + r_out * math.sin(t)) for t in arc]
    inner = [(cx + r_in * math.cos(t), cy + r_in * math.sin(t)) for t in arc[::-1]]
    return Polygon(outer + inner)


def bounds_polygon() -> Polygon:
    """The irregular operational bounds (local metres)."""
    h = HALF
    return Polygon(
        [
            (-h, -h + 3_000), (-h + 4_000, -h + 3_000), (-h + 4_000, -h), (h - 2_000, -h),
            (h, -h + 2_500), (h, -3_000), (h - 5_500, -1_500), (h - 6_000, 2_000), (h, 3_500),
            (h, h - 6_000), (h + 2_500, h - 4_000), (h + 2_500, h), (-h + 6_000, h),
            (-h, h - 5_000),
        ]
    )  # fmt: skip


def nfzs() -> list[tuple[str, str, Polygon]]:
    """(id, name, polygon) of every no-fly zone (local metres)."""
    out: list[tuple[str, str, Polygon]] = [
        ("airport-north", "North International Airport (runway and approach funnels)",
         airport(-9_000.0, 12_500.0, 20.0)),
        ("airport-south", "South Field Airport (runway and approach funnels)",
         airport(8_500.0, -13_000.0, -35.0, runway_m=2_600.0)),
        ("stadium-1", "Metro Stadium", octagon(4_800.0, 5_200.0, 420.0, 320.0)),
        ("stadium-2", "Riverside Arena", octagon(-6_500.0, -3_500.0, 360.0, 300.0)),
        ("stadium-3", "Ballpark", octagon(12_000.0, 9_000.0, 330.0, 330.0)),
        ("prison-1", "State Penitentiary (L)", l_shape(-15_000.0, -9_000.0, 1_400.0, 450.0, 15.0)),
        ("prison-2", "County Jail (U)", u_shape(1_500.0, -9_500.0, 1_300.0, 1_100.0, 350.0, -10.0)),
        ("prison-3", "Federal Detention Centre (H)",
         h_shape(14_000.0, 13_500.0, 1_200.0, 1_000.0, 300.0, 0.0)),
        ("power-plant", "Power Station (T)", t_shape(-14_500.0, 4_000.0, 1_500.0, 1_300.0, 400.0, 30.0)),
        ("harbour", "Harbour (C)", c_shape(10_200.0, 300.0, 1_600.0, 1_000.0, 80.0, 0.0)),
        ("park", "Hill Park (C)", c_shape(-3_000.0, 8_500.0, 1_200.0, 700.0, 100.0, 250.0)),
        ("refinery", "Refinery (L)", l_shape(-2_000.0, -16_500.0, 1_800.0, 600.0, 90.0)),
        ("hospital", "General Hospital (T)", t_shape(6_000.0, -3_500.0, 900.0, 800.0, 300.0, 180.0)),
    ]  # fmt: skip
    # downtown: a 5 x 5 grid of blocks around (0, 0), three left out as plazas
    block, street = 420.0, 280.0
    pitch = block + street
    plazas = {(2, 2), (0, 4), (3, 1)}
    k = 0
    for i in range(5):
        for j in range(5):
            if (i, j) in plazas:
                continue
            cx, cy = (i - 2) * pitch, (j - 2) * pitch
            k += 1
            out.append((f"block-{k:02d}", f"Downtown block {k}", rect(cx, cy, block, block)))
    return out


def vertiports(
    bounds: Polygon, zones: list[Polygon], rng: np.random.Generator
) -> list[tuple[str, str, Point]]:
    """60 vertiports: six on downtown street crossings, the rest sampled over the metro."""
    pitch = 700.0
    picked: list[tuple[str, str, Point]] = []
    crossings = [(-1.5, -1.5), (1.5, 1.5), (-1.5, 1.5), (1.5, -1.5), (0.5, -2.5), (-0.5, 2.5)]
    for a, b in crossings:
        picked.append((f"V{len(picked) + 1:02d}", f"Downtown {len(picked) + 1}", Point(a * pitch, b * pitch)))
    shrunk = bounds.buffer(-VP_CLEARANCE_M)
    grown = [z.buffer(VP_CLEARANCE_M) for z in zones]
    minx, miny, maxx, maxy = bounds.bounds
    names = ["North", "South", "East", "West", "Park", "Mill", "Bridge", "Harbor", "Field", "Hill"]
    tries = 0
    while len(picked) < 60:
        tries += 1
        if tries > 200_000:
            raise RuntimeError("could not place 60 vertiports")
        p = Point(float(rng.uniform(minx, maxx)), float(rng.uniform(miny, maxy)))
        if not shrunk.contains(p) or any(g.contains(p) for g in grown):
            continue
        spacing = 800.0 if max(abs(p.x), abs(p.y)) < 3_000 else VP_SPACING_M
        if any(p.distance(q) < spacing for _, _, q in picked):
            continue
        n = len(picked) + 1
        picked.append((f"V{n:02d}", f"{names[n % len(names)]} {n}", p))
    return picked


def build(seed: int) -> dict:
    frame = LocalFrame(LON0, LAT0)
    rng = np.random.default_rng(seed)

    def wgs(poly: Polygon) -> list[list[list[float]]]:
        ring = orient(poly, 1.0).exterior.coords
        return [[[round(float(x), 7), round(float(y), 7)] for x, y in frame.coords_to_wgs84(list(ring))]]

    bounds = bounds_polygon()
    zones = nfzs()
    for zid, _, poly in zones:
        if not poly.is_valid or not bounds.contains(poly):
            raise RuntimeError(f"{zid}: invalid or not inside the bounds")
    for i, (a, _, pa) in enumerate(zones):
        for b, _, pb in zones[i + 1 :]:
            if pa.intersects(pb):
                raise RuntimeError(f"{a} and {b} overlap")
    ports = vertiports(bounds, [p for _, _, p in zones], rng)
    features: list[dict] = [
        {
            "type": "Feature",
            "properties": {"kind": "operational_bounds", "name": "Operational bounds"},
            "geometry": {"type": "Polygon", "coordinates": wgs(bounds)},
        }
    ]
    for zid, name, poly in zones:
        features.append(
            {
                "type": "Feature",
                "properties": {"kind": "nfz", "id": zid, "name": name},
                "geometry": {"type": "Polygon", "coordinates": wgs(poly)},
            }
        )
    for vid, name, pt in ports:
        lon, lat = frame.point_to_wgs84(pt.x, pt.y)
        features.append(
            {
                "type": "Feature",
                "properties": {
                    "kind": "vertiport",
                    "id": vid,
                    "name": name,
                    "pads": PADS_PER_VERTIPORT,
                    "pad_spacing_m": PAD_SPACING_M,
                    "pad_columns": pad_columns(pt, bounds, [p for _, _, p in zones]),
                },
                "geometry": {"type": "Point", "coordinates": [round(float(lon), 7), round(float(lat), 7)]},
            }
        )
    area = bounds.area / 1e6
    return {
        "type": "FeatureCollection",
        "name": "metro",
        "description": (
            f"Synthetic metro (made-up location in the mid-Atlantic, about 40 x 40 km, {area:.0f} km^2 of "
            f"irregular operational bounds): {len(ports)} vertiports of {PADS_PER_VERTIPORT} pads each "
            f"({PAD_SPACING_M:g} m apart), "
            f"{len(zones)} no-fly zones (two "
            "airports with approach funnels, three stadiums, three prisons, a power plant, a harbour, a "
            "park, a refinery, a hospital and a downtown grid of blocks). Generated by "
            f"scenarios/make_metro.py --seed {seed}. Coordinates WGS84 lon/lat."
        ),
        "features": features,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--output", default=str(ROOT / "scenarios" / "metro.geojson"))
    ap.add_argument("--seed", type=int, default=22)
    args = ap.parse_args()
    doc = build(args.seed)
    Path(args.output).write_text(json.dumps(doc, indent=1) + "\n")
    n = {k: sum(f["properties"]["kind"] == k for f in doc["features"]) for k in ("nfz", "vertiport")}
    print(f"wrote {args.output}: {n['nfz']} NFZs, {n['vertiport']} vertiports")
    return 0


if __name__ == "__main__":
    sys.exit(main())
