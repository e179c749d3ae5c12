"""F3548 notification delivery against a real local HTTP peer (http.server on a loopback port)."""

from __future__ import annotations

import json
import random
import socket
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from implicitdict import ImplicitDict
from shapely.geometry import box
from uas_standards.astm.f3548.v21.api import PutOperationalIntentDetailsParameters

from app.adapters.notifier import NOTIFY_PATH, Notifier, RetryPolicy, notification_url
from app.domain.geo import LocalFrame
from app.domain.volume4d import f3548_time, from_operational_volume
from app.domain.volumes import OperationalVolume
from app.services.uss.publishing import notification_payload

T0 = 1_736_928_000.0  # a fixed instant (2025-01-15)


class Peer:
    """A tiny HTTP server answering each POST with the next scripted (status, headers)."""

    def __init__(self, script: list[tuple[int, dict[str, str]]]) -> None:
        self.script = list(script)
        self.requests: list[dict] = []
        peer = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 (http.server API)
                body = self.rfile.read(int(self.headers["Content-Length"]))
                peer.requests.append(
                    {"path": self.path, "headers": dict(self.headers), "json": json.loads(body)}
                )
                status, headers = peer.script.pop(0) if peer.script else (204, {})
                self.send_response(status)
                for k, v in headers.items():
                    self.send_header(k, v)
                self.send_header("Content-Length", "0")
                self.end_headers()

            def log_message(self, *args: object) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()
        self.base_url = f"http://127.0.0.1:{self.server.server_address[1]}"

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def peer_factory():
    peers: list[Peer] = []

    def make(script=()):
        p = Peer(list(script))
        peers.append(p)
        return p

    yield make
    for p in peers:
        p.close()


def operational_intent() -> dict:
    frame = LocalFrame(-77.03, 38.90)
    ov = OperationalVolume(T0, T0 + 60, box(0, 0, 100, 100), 60.0, 120.0)
    vol = from_operational_volume(ov, frame).to_f3548()
    return {
        "reference": {
            "id": "2f8343be-6482-4d1b-a474-16847c3e6f5a",
            "manager": "uss-a",
            "uss_availability": "Normal",
            "version": 1,
            "state": "Accepted",
            "ovn": "ovn-1",
            "time_start": f3548_time(T0),
            "time_end": f3548_time(T0 + 60, round_up=True),
            "uss_base_url": "http://uss-a.test",
            "subscription_id": "00000000-0000-4000-8000-000000000000",
        },
        "details": {"volumes": [vol], "off_nominal_volumes": [], "priority": 0},
    }


def test_payload_has_the_f3548_shape():
    body = notification_payload("2f8343be-6482-4d1b-a474-16847c3e6f5a", operational_intent(), [("sub-1", 3)])
    parsed = ImplicitDict.parse(body, PutOperationalIntentDetailsParameters)
    assert parsed.operational_intent.reference.ovn == "ovn-1"
    assert parsed.subscriptions[0].notification_index == 3
    deleted = notification_payload("2f8343be-6482-4d1b-a474-16847c3e6f5a", None, [("sub-1", 4)])
    assert "operational_intent" not in deleted
    ImplicitDict.parse(deleted, PutOperationalIntentDetailsParameters)
    assert notification_url("http://x.test/base/") == "http://x.test/base" + NOTIFY_PATH


def test_send_posts_the_body_with_the_peer_token(peer_factory):
    peer = peer_factory([(204, {})])
    body = notification_payload("id-1", operational_intent(), [("s", 1)])
    with Notifier(token_provider=lambda url: f"token-for-{url}") as notifier:
        result = notifier.send(peer.base_url, body)
    assert result.ok and result.status == 204
    (req,) = peer.requests
    assert req["path"] == NOTIFY_PATH
    assert req["json"] == body
    assert req["headers"]["Authorization"] == f"Bearer token-for-{peer.base_url}"


def test_server_errors_are_retried_with_growing_backoff(peer_factory):
    peer = peer_factory([(503, {}), (500, {}), (204, {})])
    waits: list[float] = []
    with Notifier() as notifier:
        result, attempts = notifier.deliver(
            peer.base_url, {"x": 1}, RetryPolicy(base_delay_s=0.5, jitter=0.0), sleep=waits.append
        )
    assert result.ok and attempts == 3
    assert waits == [0.5, 1.0]
    assert len(peer.requests) == 3


def test_client_errors_are_permanent(peer_factory):
    peer = peer_factory([(400, {})])
    with Notifier() as notifier:
        result, attempts = notifier.deliver(peer.base_url, {"x": 1}, sleep=lambda s: None)
    assert not result.ok and result.permanent and result.status == 400 and attempts == 1


def test_retry_after_is_honoured_and_attempts_are_bounded(peer_factory):
    peer = peer_factory([(429, {"Retry-After": "7"})] * 3)
    waits: list[float] = []
    with Notifier() as notifier:
        result, attempts = notifier.deliver(
            peer.base_url,
            {"x": 1},
            RetryPolicy(max_attempts=3, base_delay_s=0.1, jitter=0.0),
            sleep=waits.append,
        )
    assert not result.ok and not result.permanent and result.status == 429
    assert attempts == 3 and waits == [7.0, 7.0]


def test_an_unreachable_peer_is_a_retryable_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again when the block ends: nothing listens there
    with Notifier(timeout_s=2.0) as notifier:
        result = notifier.send(f"http://127.0.0.1:{port}", {"x": 1})
    assert not result.ok and not result.permanent and "ConnectError" in (result.error or "")
    with Notifier() as notifier:
        assert notifier.send("not a url", {"x": 1}).ok is False


def test_backoff_is_exponential_capped_and_jittered():
    policy = RetryPolicy(base_delay_s=1.0, max_delay_s=30.0, jitter=0.0)
    assert [policy.delay(n) for n in range(1, 8)] == [1, 2, 4, 8, 16, 30, 30]
    jittered = RetryPolicy(base_delay_s=10.0, jitter=0.2)
    rng = random.Random(0)
    samples = [jittered.delay(1, rng=rng) for _ in range(200)]
    assert 8.0 <= min(samples) < 9.0 and 11.0 < max(samples) <= 12.0
    assert policy.exhausted(9) is False and policy.exhausted(10) and RetryPolicy(max_attempts=3).exhausted(3)
