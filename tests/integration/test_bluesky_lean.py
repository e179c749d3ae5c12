"""The leaner BlueSky step (app.adapters.bluesky_lean) flies the same traces as BlueSky's own, bit for bit.

One engine in this process (BlueSky initialised once, ~5 s) flies the same jobs with the lean functions
in place and then with BlueSky's originals back. The lean waypoint switching
(app.adapters.bluesky_passing) must have switched waypoints itself, never handing a step to BlueSky's
loop; when it does hand them over (a route it does not cover), the traces are the same too.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from app.adapters import bluesky_kinematics, bluesky_lean, bluesky_passing
from app.adapters.bluesky import default_cache_dir
from app.adapters.bluesky_engine import Engine, Payload
from app.domain.contracts.simulation import MonteCarloSettings, SimulationJob
from tests.sim_helpers import FRAME, HandRoute

pytestmark = pytest.mark.bluesky

DOGLEG = HandRoute(np.array([[0.0, 0.0], [600.0, 0.0], [600.0, 500.0], [1100.0, 900.0]]))
LONG = HandRoute(np.array([[0.0, 0.0], [1500.0, 0.0], [1500.0, 1500.0]]), cruise_speed_mps=24.0)


def _jobs() -> list[Payload]:
    keep = MonteCarloSettings(aircraft=30, chunk_s=20.0, turn_radius_m=45.0, seed=3)
    free = MonteCarloSettings(aircraft=20, chunk_s=30.0, seed=4)
    # Continuous flight: the guidance set at a waypoint switch flies the next leg (no teleport resets it).
    flown = MonteCarloSettings(aircraft=20, chunk_s=30.0, seed=5, reinjection="none")
    return [
        Payload.of(SimulationJob.from_route(route, FRAME, s))
        for route, s in ((DOGLEG, keep), (LONG, keep), (DOGLEG, free), (DOGLEG, flown))
    ]


def test_lean_steps_fly_the_same_traces_as_bluesky(monkeypatch: pytest.MonkeyPatch) -> None:
    if not bluesky_lean.supported():
        pytest.skip("the lean functions mirror another BlueSky version")
    engine = Engine(default_cache_dir())
    switched = []
    real_switch = bluesky_passing._switch
    monkeypatch.setattr(bluesky_passing, "_switch", lambda *a: switched.append(len(a[3])) or real_switch(*a))
    before = dict(bluesky_passing.STATS)
    lean = engine.simulate(_jobs())
    assert isinstance(engine.bs.traf.ap.update, bluesky_lean.partial)  # they were in place
    assert isinstance(engine.bs.traf.perf.limits, bluesky_lean.partial)
    assert isinstance(engine.bs.traf.update_airspeed, bluesky_kinematics.partial)
    assert isinstance(engine.bs.traf.aporasas.update, bluesky_kinematics.partial)
    assert bluesky_passing.STATS["vectorised"] > before["vectorised"]
    assert bluesky_passing.STATS["fallback"] == before["fallback"]  # every step switched by the lean code
    assert sum(switched) > 0  # aircraft did switch waypoints there

    # Routes it does not cover go to BlueSky's loop, whole steps at a time: the same traces again.
    monkeypatch.setattr(bluesky_passing, "plain_route", lambda route: False)
    monkeypatch.setattr("app.adapters.bluesky_fleet.plain_route", lambda route: False)
    handed = engine.simulate(_jobs())
    assert bluesky_passing.STATS["fallback"] > before["fallback"]

    import bluesky.traffic.traffic as traffic_module
    from bluesky.tools import aero

    for name in bluesky_lean.MEMOISED:  # BlueSky's own functions back
        for module in (aero, traffic_module):
            fn = getattr(module, name, None)
            if fn is not None and hasattr(fn, "__wrapped__"):
                monkeypatch.setattr(module, name, fn.__wrapped__)
    monkeypatch.setattr(bluesky_lean, "install", lambda bs: False)
    monkeypatch.setattr(bluesky_kinematics, "install", lambda bs: False)
    for name in ("update_airspeed", "update_groundspeed", "update_pos"):
        monkeypatch.delitem(engine.bs.traf.__dict__, name)
    monkeypatch.delitem(engine.bs.traf.aporasas.__dict__, "update")
    from bluesky.core.entity import getproxied

    bs = engine.bs
    monkeypatch.setitem(bs.traf.ap.__dict__, "update", getproxied(bs.traf.ap).update)
    monkeypatch.setitem(bs.traf.perf.__dict__, "limits", getproxied(bs.traf.perf).limits)
    plain = engine.simulate(_jobs())
    assert not isinstance(bs.traf.ap.update, bluesky_lean.partial)
    assert not isinstance(bs.traf.perf.limits, bluesky_lean.partial)
    assert not isinstance(bs.traf.update_airspeed, bluesky_kinematics.partial)
    assert not isinstance(bs.traf.aporasas.update, bluesky_kinematics.partial)

    assert len(lean) == len(plain) == len(handed) == 4
    for a, b, c in zip(lean, plain, handed, strict=True):
        for f in fields(a):
            x, y, z = getattr(a, f.name), getattr(b, f.name), getattr(c, f.name)
            assert (x is None and y is None and z is None) or (
                np.array_equal(x, y) and np.array_equal(z, y)
            ), f.name
