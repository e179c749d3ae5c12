"""A scripted Simulator for the service tests: it returns chosen traces instead of flying BlueSky.

By default the fleet flies the job's polyline exactly and keeps its schedule: aircraft i drifts from
the nominal progress (cruise x t) at its own rate, spread evenly over +- ``spread_mps``, by at most
``drift_m`` metres (no take-off scatter, so the traces are thin and deterministic), sampled every
``settings.sample_s`` until the last aircraft arrives. A test forces a bad contract with
``offset_m`` (every position moved sideways, metres north), ``delay_s`` (the fleet departs this much
late, so the contract outlasts its corridor), ``altitude_m`` (flown altitude instead of the job's) or
``before_return`` (a callback run after "flying" and before the traces are returned: the moment to
change the world under a running job). ``calls`` counts the jobs flown.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence

import numpy as np

from app.domain.contracts.simulation import ARRIVED, SimulationJob, Traces


class ScriptedSimulator:
    def __init__(
        self,
        spread_mps: float = 0.5,
        drift_m: float = 20.0,
        aircraft: int = 9,
        offset_m: float = 0.0,
        delay_s: float = 0.0,
        altitude_m: float | None = None,
        before_return: Callable[[int], None] | None = None,
    ) -> None:
        self.spread_mps = spread_mps
        self.drift_m = drift_m
        self.aircraft = aircraft
        self.offset_m = offset_m
        self.delay_s = delay_s
        self.altitude_m = altitude_m
        self.before_return = before_return
        self.calls = 0

    def traces(self, job: SimulationJob) -> Traces:
        rate = np.linspace(-self.spread_mps, self.spread_mps, self.aircraft)  # m/s off the schedule
        v = job.cruise_speed_mps
        dt = float(job.settings.sample_s)
        total = job.length_m
        t_end = self.delay_s + (total + self.drift_m) / v
        t = np.arange(0.0, np.ceil(t_end / dt) * dt + dt / 2, dt)
        fly = np.maximum(t[:, None] - self.delay_s, 0.0)
        drift = np.clip(fly * rate[None, :], -self.drift_m, self.drift_m)
        s = np.clip(fly * v + drift, 0.0, total)  # (T, N) progress, metres
        x = np.interp(s, job.wp_dist, job.waypoints_xy[:, 0])
        y = np.interp(s, job.wp_dist, job.waypoints_xy[:, 1]) + self.offset_m
        leg = np.searchsorted(job.wp_dist, s, side="right")  # active waypoint index (1..n-1)
        active = np.where(s >= total - 1e-9, ARRIVED, np.clip(leg, 1, job.n_waypoints - 1))
        active[0] = 1  # everyone is flying at t = 0
        alt = self.altitude_m if self.altitude_m is not None else job.settings.altitude_m
        return Traces(
            t=t,
            x=x,
            y=y,
            alt=np.full(x.shape, float(alt)),
            active=active.astype(np.int64),
            tas=np.full(x.shape, float(v)),
            chunk=(t // job.settings.chunk_s).astype(np.int64),
        )

    def simulate(self, jobs: Sequence[SimulationJob]) -> list[Traces]:
        return [tr for _, tr in self.simulate_iter(jobs)]

    def simulate_iter(self, jobs: Sequence[SimulationJob]) -> Iterator[tuple[int, Traces]]:
        out = [self.traces(j) for j in jobs]
        self.calls += 1
        if self.before_return is not None:
            self.before_return(self.calls)
        yield from enumerate(out)
