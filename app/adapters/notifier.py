"""Delivery of ASTM F3548-21 notifications to peer USSs over HTTP (httpx), with retries and backoff.

A notification is ``POST {peer_base_url}/uss/v1/operational_intents`` with a
``PutOperationalIntentDetailsParameters`` body (``operational_intent_id``, ``operational_intent`` with
``reference`` and ``details``, omitted when the intent was deleted, and ``subscriptions``). Any 2xx is a
delivery. Network errors, timeouts, 408, 425, 429 and 5xx are retried with exponential backoff (and a
peer's ``Retry-After`` is honoured); other 4xx answers are permanent failures that no retry can fix.

The notifier makes one attempt per :meth:`Notifier.send`; the durable retry loop lives in the outbox
(a table written in the same transaction as the change): :func:`drain_outbox` claims due rows, sends
each once, and records the delivery, the next attempt time from :class:`RetryPolicy`, or the failure.
"""

from __future__ import annotations

import logging
import random
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from email.utils import parsedate_to_datetime
from typing import Any, Protocol

import httpx

log = logging.getLogger(__name__)

NOTIFY_PATH = "/uss/v1/operational_intents"
RETRYABLE_STATUS = frozenset({408, 425, 429})

TokenProvider = Callable[[str], str | None]
"""peer base URL -> bearer token (scope utm.strategic_coordination) for that peer, or None."""


def notification_url(peer_base_url: str) -> str:
    """The F3548 notification endpoint of a peer (its base URL may not end in '/')."""
    return peer_base_url.rstrip("/") + NOTIFY_PATH


@dataclass(frozen=True)
class DeliveryResult:
    """The outcome of one attempt. ``permanent`` failures are not worth retrying."""

    ok: bool
    status: int | None = None
    error: str | None = None
    permanent: bool = False
    retry_after_s: float | None = None


@dataclass(frozen=True)
class RetryPolicy:
    """Exponential backoff: attempt n (1-based) failed -> wait base * 2^(n-1), capped, +/- jitter."""

    max_attempts: int = 10
    base_delay_s: float = 1.0
    max_delay_s: float = 300.0
    jitter: float = 0.2

    def delay(
        self, attempt: int, retry_after_s: float | None = None, rng: random.Random | None = None
    ) -> float:
        """Seconds to wait after failed attempt number ``attempt`` (>= 1) before the next one."""
        base = min(self.max_delay_s, self.base_delay_s * (2.0 ** max(attempt - 1, 0)))
        r = (rng or random).uniform(-self.jitter, self.jitter)
        wait = base * (1.0 + r)
        if retry_after_s is not None:
            wait = max(wait, min(retry_after_s, self.max_delay_s))
        return wait

    def exhausted(self, attempts: int) -> bool:
        return attempts >= self.max_attempts


def _retry_after(value: str | None) -> float | None:
    if not value:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        return max(0.0, parsedate_to_datetime(value).timestamp() - time.time())
    except (TypeError, ValueError):
        return None


class Notifier:
    """Sends F3548 notifications with an ``httpx.Client`` (one attempt per :meth:`send`)."""

    def __init__(
        self,
        client: httpx.Client | None = None,
        token_provider: TokenProvider | None = None,
        timeout_s: float = 5.0,
    ) -> None:
        self._own_client = client is None
        self.client = client or httpx.Client(timeout=timeout_s)
        self.token_provider = token_provider
        self.timeout_s = timeout_s

    def close(self) -> None:
        if self._own_client:
            self.client.close()

    def __enter__(self) -> Notifier:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send(self, peer_base_url: str, payload: Mapping[str, Any]) -> DeliveryResult:
        """One POST of ``payload`` to the peer; never raises for network or HTTP failures."""
        headers = {"Content-Type": "application/json"}
        if self.token_provider is not None:
            token = self.token_provider(peer_base_url)
            if token:
                headers["Authorization"] = f"Bearer {token}"
        try:
            resp = self.client.post(
                notification_url(peer_base_url), json=dict(payload), headers=headers, timeout=self.timeout_s
            )
        except httpx.InvalidURL as exc:
            return DeliveryResult(False, error=f"invalid peer URL: {exc}", permanent=True)
        except httpx.HTTPError as exc:
            return DeliveryResult(False, error=f"{type(exc).__name__}: {exc}")
        if resp.is_success:
            return DeliveryResult(True, status=resp.status_code)
        retryable = resp.status_code >= 500 or resp.status_code in RETRYABLE_STATUS
        return DeliveryResult(
            False,
            status=resp.status_code,
            error=f"HTTP {resp.status_code}: {resp.text[:200]}",
            permanent=not retryable,
            retry_after_s=_retry_after(resp.headers.get("Retry-After")),
        )

    def deliver(
        self,
        peer_base_url: str,
        payload: Mapping[str, Any],
        policy: RetryPolicy | None = None,
        sleep: Callable[[float], None] = time.sleep,
    ) -> tuple[DeliveryResult, int]:
        """Send with in-process retries (for tools and tests); returns the last result and the attempts."""
        policy = policy or RetryPolicy()
        attempt = 0
        while True:
            attempt += 1
            result = self.send(peer_base_url, payload)
            if result.ok or result.permanent or policy.exhausted(attempt):
                return result, attempt
            sleep(policy.delay(attempt, result.retry_after_s))


# -------------------------------------------------------------------- outbox driving


@dataclass(frozen=True)
class OutboxItem:
    """One pending notification: ``attempts`` made so far."""

    id: int
    peer_base_url: str
    payload: dict[str, Any]
    attempts: int = 0
    created_at: float | None = None  # POSIX seconds it was queued (the delivery latency's start)


class Outbox(Protocol):
    """The notification outbox (a database table); implemented in ``app.adapters.db``."""

    def claim_due(self, limit: int, lease_s: float) -> list[OutboxItem]:
        """Due items, leased for ``lease_s`` seconds so that no other worker sends them meanwhile."""

    def mark_delivered(self, item_id: int, status: int | None) -> None: ...

    def mark_retry(self, item_id: int, attempts: int, delay_s: float, error: str | None) -> None: ...

    def mark_failed(self, item_id: int, attempts: int, error: str | None) -> None: ...


@dataclass
class DrainStats:
    delivered: int = 0
    retried: int = 0
    failed: int = 0
    errors: list[str] = field(default_factory=list)
    latencies_s: list[float] = field(default_factory=list)  # queued -> delivered, of each delivered

    @property
    def claimed(self) -> int:
        return self.delivered + self.retried + self.failed


def drain_outbox(
    outbox: Outbox, notifier: Notifier, policy: RetryPolicy, limit: int = 50, lease_s: float = 60.0
) -> DrainStats:
    """Send every due outbox item once and record the outcome (delivered / retry later / failed)."""
    stats = DrainStats()
    for item in outbox.claim_due(limit, lease_s):
        result = notifier.send(item.peer_base_url, item.payload)
        attempts = item.attempts + 1
        if result.ok:
            outbox.mark_delivered(item.id, result.status)
            stats.delivered += 1
            if item.created_at is not None:
                stats.latencies_s.append(time.time() - item.created_at)
        elif result.permanent or policy.exhausted(attempts):
            outbox.mark_failed(item.id, attempts, result.error)
            log.warning(
                "notification %s to %s failed for good: %s", item.id, item.peer_base_url, result.error
            )
            stats.failed += 1
            stats.errors.append(result.error or "")
        else:
            outbox.mark_retry(item.id, attempts, policy.delay(attempts, result.retry_after_s), result.error)
            stats.retried += 1
            stats.errors.append(result.error or "")
    return stats
