"""The leaner BlueSky step (app.adapters.bluesky_lean) flies the same traces as BlueSky's own, bit for bit.

One engine in this process (BlueSky initialised once, ~5 s) flies the same jobs with the lean functions
in place and then with BlueSky's originals back.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from app.adapters import bluesky_lean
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
    return [
        Payload.of(SimulationJob.from_route(route, FRAME, s))
        for route, s in ((DOGLEG, keep), (LONG, keep), (DOGLEG, free))
    ]


def test_lean_steps_fly_the_same_traces_as_bluesky(monkeypatch: pytest.MonkeyPatch) -> None:
    if not bluesky_lean.supported():
        pytest.skip("the lean functions mirror another BlueSky version")
    engine = Engine(default_cache_dir())
    lean = engine.simulate(_jobs())
    assert isinstance(engine.bs.traf.ap.update, bluesky_lean.partial)  # they were in place
    assert isinstance(engine.bs.traf.perf.limits, bluesky_lean.partial)

    import bluesky.traffic.traffic as traffic_module
    from bluesky.tools import aero

    for name in bluesky_lean.MEMOISED:  # BlueSky's own functions back
        for module in (aero, traffic_module):
            fn = getattr(module, name, None)
            if fn is not None and hasattr(fn, "__wrapped__"):
                monkeypatch.setattr(module, name, fn.__wrapped__)
    monkeypatch.setattr(bluesky_lean, "install", lambda bs: False)
    from bluesky.core.entity import getproxied

    bs = engine.bs
    monkeypatch.setitem(bs.traf.ap.__dict__, "update", getproxied(bs.traf.ap).update)
    monkeypatch.setitem(bs.traf.perf.__dict__, "limits", getproxied(bs.traf.perf).limits)
    plain = engine.simulate(_jobs())
    assert not isinstance(bs.traf.ap.update, bluesky_lean.partial)
    assert not isinstance(bs.traf.perf.limits, bluesky_lean.partial)

    assert len(lean) == len(plain) == 3
    for a, b in zip(lean, plain, strict=True):
        for f in fields(a):
            x, y = getattr(a, f.name), getattr(b, f.name)
            assert (x is None and y is None) or np.array_equal(x, y), f.name
