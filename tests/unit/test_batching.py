"""The batching layer: concurrent callers' jobs share one inner run, each gets its own traces, and a
failing contract fails alone (a scripted inner simulator: no BlueSky)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import pytest

from app.adapters.batching import BatchingSimulator
from app.domain.contracts.simulation import MonteCarloSettings, SimulationJob, Traces
from app.domain.geo import LocalFrame
from tests.scripted_sim import ScriptedSimulator

FRAME = LocalFrame(-77.0, 38.9)


class Recording:
    """The scripted simulator, recording each run's jobs; a run holding a job of ``poison`` type fails
    (as BlueSky fails a whole run for one unknown aircraft type)."""

    def __init__(self, poison: str = "BAD") -> None:
        self.scripted = ScriptedSimulator()
        self.poison = poison
        self.runs: list[int] = []
        self.lock = threading.Lock()

    def simulate(self, jobs: Sequence[SimulationJob]) -> list[Traces]:
        return [tr for _, tr in self.simulate_iter(jobs)]

    def simulate_iter(self, jobs: Sequence[SimulationJob]) -> Iterator[tuple[int, Traces]]:
        with self.lock:
            self.runs.append(len(jobs))
        for k, job in enumerate(jobs):
            if job.settings.aircraft_type == self.poison:
                raise RuntimeError(f"unknown aircraft type {self.poison}")
            yield k, self.scripted.traces(job)


@dataclass(frozen=True, eq=False)
class Route:
    waypoints: np.ndarray
    departure: float
    cruise_speed_mps: float


def job(k: int, aircraft_type: str = "AMZN") -> SimulationJob:
    route = Route(np.array([[0.0, 0.0], [500.0 + 100 * k, 200.0]]), 0.0, 15.0 + k)
    return SimulationJob.from_route(route, FRAME, MonteCarloSettings(aircraft_type=aircraft_type, seed=k))


def together(
    sim: BatchingSimulator, requests: list[list[SimulationJob]]
) -> list[list[Traces] | BaseException]:
    """Every request from its own thread, all released at once (as concurrent contract jobs)."""
    start = threading.Barrier(len(requests))

    def call(jobs: list[SimulationJob]) -> list[Traces] | BaseException:
        start.wait()
        try:
            return sim.simulate(jobs)
        except Exception as exc:
            return exc

    with ThreadPoolExecutor(len(requests)) as pool:
        return list(pool.map(call, requests))


def same(a: Traces, b: Traces) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("t", "x", "y", "alt", "active"))


def test_concurrent_callers_share_one_run_and_get_their_own_traces() -> None:
    inner = Recording()
    sim = BatchingSimulator(inner, max_batch=3, window_s=5.0)
    requests = [[job(0)], [job(1), job(2)], [job(3)]]
    got = together(sim, requests)
    assert inner.runs == [4]  # one run of the three requests' four jobs (the window did not expire)
    assert sim.sizes == [3]
    for req, out in zip(requests, got, strict=True):
        assert isinstance(out, list)
        assert [same(tr, inner.scripted.traces(j)) for tr, j in zip(out, req, strict=True)] == [True] * len(
            req
        )
    sim.close()


def test_a_run_holds_at_most_max_batch_requests() -> None:
    inner = Recording()
    sim = BatchingSimulator(inner, max_batch=2, window_s=2.0)
    got = together(sim, [[job(k)] for k in range(5)])
    assert all(isinstance(g, list) for g in got)
    assert sorted(sim.sizes, reverse=True)[:2] == [2, 2] and sum(sim.sizes) == 5
    assert max(sim.sizes) <= 2
    sim.close()


def test_requests_arriving_in_a_burst_longer_than_the_window_share_one_run() -> None:
    """Each request comes 0.3 s after the previous one, the last 1.2 s after the first: a window of 1 s
    counted from the first request would fly four and leave the fifth; waiting until none came for 1 s
    flies all five together (and max_wait_s bounds the wait)."""
    inner = Recording()
    sim = BatchingSimulator(inner, max_batch=8, window_s=1.0)

    def call(k: int) -> list[Traces]:
        time.sleep(0.3 * k)
        return sim.simulate([job(k)])

    with ThreadPoolExecutor(5) as pool:
        got = list(pool.map(call, range(5)))
    assert sim.sizes == [5] and inner.runs == [5]
    assert all(same(g[0], inner.scripted.traces(job(k))) for k, g in enumerate(got))
    assert sim.max_wait_s == 10.0
    with pytest.raises(ValueError, match="max_wait_s"):
        BatchingSimulator(inner, max_batch=2, window_s=1.0, max_wait_s=0.5)
    sim.close()


def test_a_failing_contract_fails_alone_and_the_others_get_their_traces() -> None:
    inner = Recording()
    sim = BatchingSimulator(inner, max_batch=3, window_s=5.0)
    requests = [[job(0)], [job(1, aircraft_type="BAD")], [job(2)]]
    got = together(sim, requests)
    assert isinstance(got[1], RuntimeError) and "unknown aircraft type" in str(got[1])
    for k in (0, 2):
        out = got[k]
        assert isinstance(out, list) and same(out[0], inner.scripted.traces(requests[k][0]))
    assert inner.runs[0] == 3  # the shared run, then each unfinished request alone
    assert len(inner.runs) >= 2 and all(n == 1 for n in inner.runs[1:])
    sim.close()


def test_a_window_of_zero_flies_a_lone_caller_at_once_and_close_stops_the_thread() -> None:
    inner = Recording()
    sim = BatchingSimulator(inner, max_batch=8, window_s=0.0)
    assert same(sim.simulate([job(0)])[0], inner.scripted.traces(job(0)))
    sim.close()
    with pytest.raises(RuntimeError, match="closed"):
        sim.simulate([job(1)])
    with pytest.raises(ValueError):
        BatchingSimulator(inner, max_batch=0)
