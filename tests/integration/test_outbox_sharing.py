"""Two workers draining one outbox (real PostGIS, a real loopback HTTP peer): every notification is
delivered exactly once (``FOR UPDATE SKIP LOCKED`` leases), and a peer receives each intent's
notifications in the order they were written, although the two workers interleave."""

from __future__ import annotations

import json
import threading
import time
import uuid
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import psycopg
import pytest

from app.adapters.db.engine import make_engine
from app.adapters.db.uss_repositories import OutboxStore
from app.adapters.notifier import Notifier, RetryPolicy, drain_outbox
from app.settings import DatabaseSettings

pytestmark = [pytest.mark.db]

INTENTS = 4
PER_INTENT = 6


class RecordingPeer:
    """A loopback peer that records (intent, n, worker thread) per POST and answers 204 slowly."""

    def __init__(self, delay_s: float = 0.02) -> None:
        self.received: list[tuple[str, int]] = []
        self.lock = threading.Lock()
        peer = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 (http.server API)
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                time.sleep(delay_s)  # slow enough that the two workers overlap
                with peer.lock:
                    peer.received.append((body["test_intent"], body["test_n"]))
                self.send_response(204)
                self.send_header("Content-Length", "0")
                self.end_headers()

            def log_message(self, *args: object) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        threading.Thread(target=self.server.serve_forever, daemon=True).start()
        self.base_url = f"http://127.0.0.1:{self.server.server_address[1]}"

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def test_two_workers_share_the_outbox_once_each_and_in_order_per_intent(fresh_db):
    peer = RecordingPeer()
    intents = [str(uuid.uuid4()) for _ in range(INTENTS)]
    with psycopg.connect(fresh_db, autocommit=True) as conn:
        for n in range(PER_INTENT):  # written interleaved: intent order is by id within each intent
            for i in intents:
                conn.execute(
                    "INSERT INTO uss_outbox (peer_base_url, operational_intent_id, payload) "
                    "VALUES (%s, %s, %s::jsonb)",
                    (peer.base_url, i, json.dumps({"test_intent": i, "test_n": n})),
                )
    engine = make_engine(DatabaseSettings(url=fresh_db))
    policy = RetryPolicy(max_attempts=3, base_delay_s=0.1, max_delay_s=0.5)
    claimed = {0: 0, 1: 0}
    start = threading.Barrier(2)
    errors: list[BaseException] = []

    def worker(k: int) -> None:
        try:
            store = OutboxStore(engine)
            with Notifier(timeout_s=5.0) as notifier:
                start.wait()
                idle = 0
                while idle < 20:  # stop after 20 empty rounds in a row
                    stats = drain_outbox(store, notifier, policy, limit=2, lease_s=30.0)
                    claimed[k] += stats.claimed
                    idle = 0 if stats.claimed else idle + 1
                    if not stats.claimed:
                        time.sleep(0.02)
        except BaseException as exc:  # surfaced below
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(k,)) for k in (0, 1)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=120)
    peer.close()
    engine.dispose()
    assert not errors, errors
    assert len(peer.received) == INTENTS * PER_INTENT  # nothing lost, nothing sent twice
    assert len(set(peer.received)) == INTENTS * PER_INTENT
    for i in intents:
        assert [n for j, n in peer.received if j == i] == list(range(PER_INTENT)), i
    assert claimed[0] > 0 and claimed[1] > 0, claimed  # both workers did part of the work
    assert claimed[0] + claimed[1] == INTENTS * PER_INTENT
    with psycopg.connect(fresh_db) as conn:
        left = conn.execute(
            "SELECT count(*) FROM uss_outbox WHERE delivered_at IS NULL OR attempts <> 1"
        ).fetchone()
    assert left == (0,)
