"""POSTs waiting to be planned do not hold the threads reads need (API_PLANNING_THREADS).

A real uvicorn server in this process, so that the test can hold the view's mutex (what a long search
holds) while more POSTs arrive than the server has threads (anyio's default pool: 40).
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import uvicorn

from tests.api.test_api import INTENT, T0
from tests.conftest import free_port
from tests.timeutil import iso

POSTS = 44  # more than the 40 threads of the default pool


def _intent(k: int) -> dict:
    """The test intent an hour later per k: each plans in an empty sky (quickly)."""
    t = T0 + 3600 * k
    return {**INTENT, "earliest_departure": iso(t), "latest_departure": iso(t + 300)}


def test_reads_answer_while_posts_wait_for_the_planner(container):
    from app.api.app import create_app

    port = free_port()
    server = uvicorn.Server(
        uvicorn.Config(create_app(container=container), host="127.0.0.1", port=port, log_level="warning")
    )
    serving = threading.Thread(target=server.run, daemon=True)
    serving.start()
    base = f"http://127.0.0.1:{port}"
    while not server.started:
        time.sleep(0.05)
    view = container.ctx.view
    view.mutex.acquire()  # every POST now waits for the planner, as behind one long search
    released = False
    try:
        with ThreadPoolExecutor(POSTS) as pool, httpx.Client(base_url=base, timeout=60) as http:
            posts = [
                pool.submit(httpx.post, f"{base}/operations", json=_intent(k), timeout=120)
                for k in range(POSTS)
            ]
            time.sleep(2.0)  # the POSTs are in: on the planning threads or queued before them
            assert not any(f.done() for f in posts)
            t0 = time.perf_counter()
            r = http.get("/operations", params={"limit": 1})
            waited = time.perf_counter() - t0
            assert r.status_code == 200, r.text
            assert waited < 10.0, f"a read waited {waited:.1f} s behind the queued POSTs"
            view.mutex.release()
            released = True
            answers = [f.result(timeout=120) for f in posts]
        assert [a.status_code for a in answers] == [202] * POSTS  # every queued POST planned and stored
    finally:
        if not released:
            view.mutex.release()
        server.should_exit = True
        serving.join(timeout=20)


def test_a_post_whose_client_left_while_queued_is_not_planned(container):
    """POSTs time out on the client while the planner is busy: once it is free, only those already on a
    planning thread are stored; the others are dropped unplanned (their clients are gone)."""
    from app.api.app import create_app
    from app.services.operations.queries import list_operations

    server = uvicorn.Server(
        uvicorn.Config(
            create_app(container=container), host="127.0.0.1", port=free_port(), log_level="warning"
        )
    )
    serving = threading.Thread(target=server.run, daemon=True)
    serving.start()
    while not server.started:
        time.sleep(0.05)
    base = f"http://127.0.0.1:{server.config.port}"
    view = container.ctx.view
    threads = container.settings.api.planning_threads
    view.mutex.acquire()
    try:
        with ThreadPoolExecutor(8) as pool:
            posts = [pool.submit(_post_giving_up, base, _intent(k)) for k in range(8)]
            assert [f.result(timeout=60) for f in posts] == ["gave up"] * 8
        view.mutex.release()
        time.sleep(3.0)  # the queued requests get their turn, and see their clients gone
        stored = list_operations(container.ctx, None, None, 100, 0)
        assert len(stored) <= threads, f"{len(stored)} of 8 abandoned POSTs were planned and stored"
    finally:
        if view.mutex._is_owned():  # type: ignore[attr-defined]
            view.mutex.release()
        server.should_exit = True
        serving.join(timeout=20)


def _post_giving_up(base: str, body: dict) -> str:
    try:
        httpx.post(f"{base}/operations", json=body, timeout=1.0)
    except httpx.TimeoutException:
        return "gave up"
    return "answered"


def test_a_post_that_waits_too_long_for_the_planner_is_answered_503_with_retry_after(fresh_db):
    """API_PLANNING_QUEUE_S: while the planner is busy, POSTs queued beyond it are shed (503, Retry-After,
    problem+json) instead of waiting for clients that will have given up; the ones on a thread are planned."""
    from app.api.app import create_app
    from app.bootstrap import build
    from app.settings import ApiSettings, DatabaseSettings, Settings

    container = build(
        Settings(database=DatabaseSettings(url=fresh_db), api=ApiSettings(planning_queue_s=1.0))
    )
    server = uvicorn.Server(
        uvicorn.Config(
            create_app(container=container), host="127.0.0.1", port=free_port(), log_level="warning"
        )
    )
    serving = threading.Thread(target=server.run, daemon=True)
    serving.start()
    while not server.started:
        time.sleep(0.05)
    base = f"http://127.0.0.1:{server.config.port}"
    threads = container.settings.api.planning_threads
    view = container.ctx.view
    view.mutex.acquire()
    released = False
    try:
        with ThreadPoolExecutor(threads + 2) as pool:
            posts = [
                pool.submit(httpx.post, f"{base}/operations", json=_intent(k), timeout=60)
                for k in range(threads + 2)
            ]
            time.sleep(3.0)  # past the queue bound: the two without a thread are answered
            shed = [f.result() for f in posts if f.done()]
            view.mutex.release()
            released = True
            answers = [f.result(timeout=60) for f in posts]
        assert [r.status_code for r in shed] == [503, 503]
        for r in shed:
            assert r.headers["Retry-After"] == "5"
            assert r.headers["content-type"].startswith("application/problem+json")
            assert "API_PLANNING_QUEUE_S" in r.json()["detail"]
        assert sorted(r.status_code for r in answers) == [202] * threads + [503, 503]
    finally:
        if not released:
            view.mutex.release()
        server.should_exit = True
        serving.join(timeout=20)
        container.close()
