"""The worker's notification loop: deliver the F3548 outbox to peer USSs (retries and backoff).

Runs as an asyncio task beside the procrastinate worker (wired in :func:`app.bootstrap.run_worker`);
the HTTP calls and the database work run in a thread. Several workers share the outbox safely (rows
are leased with ``FOR UPDATE SKIP LOCKED``). A database outage only pauses the loop.
"""

from __future__ import annotations

import asyncio
import logging
import time
from pathlib import Path

from sqlalchemy import Engine

from app.adapters import metrics
from app.adapters.db.uss_repositories import OutboxStore
from app.adapters.notifier import DrainStats, Notifier, RetryPolicy, drain_outbox
from app.settings import AuthSettings, UssSettings

log = logging.getLogger(__name__)

SCOPE = "utm.strategic_coordination"


class PeerTokens:
    """Bearer tokens for calling peers: a configured token file, or (AUTH_MODE=dev) a minted dev token."""

    def __init__(self, uss: UssSettings, auth: AuthSettings) -> None:
        self.uss = uss
        self.auth = auth
        self._cached: tuple[str, float] | None = None
        self._warned = False

    def __call__(self, peer_base_url: str) -> str | None:
        if self.uss.peer_token_file:
            return Path(self.uss.peer_token_file).read_text().strip() or None
        if self.auth.mode == "dev":
            now = time.time()
            if self._cached is None or self._cached[1] < now + 60:
                from app.adapters.tokens import mint_dev_token

                ttl = 3600.0
                audience = self.uss.peer_audience or self.auth.audience
                settings = self.auth.model_copy(update={"audience": audience})
                self._cached = (mint_dev_token(settings, self.uss.manager, [SCOPE], ttl_s=ttl), now + ttl)
            return self._cached[0]
        if not self._warned:
            log.warning("no token for calling peer USSs (set USS_PEER_TOKEN_FILE); notifying without one")
            self._warned = True
        return None


def policy_for(uss: UssSettings) -> RetryPolicy:
    return RetryPolicy(
        max_attempts=uss.notify_max_attempts,
        base_delay_s=uss.notify_base_delay_s,
        max_delay_s=uss.notify_max_delay_s,
    )


def drain_once(engine: Engine, notifier: Notifier, policy: RetryPolicy, limit: int = 50) -> DrainStats:
    stats = drain_outbox(OutboxStore(engine), notifier, policy, limit=limit)
    metrics.outbox_round(stats.delivered, stats.retried, stats.failed, stats.latencies_s)
    return stats


async def run_outbox(engine: Engine, uss: UssSettings, auth: AuthSettings) -> None:
    """Deliver due notifications until cancelled."""
    policy = policy_for(uss)
    with Notifier(token_provider=PeerTokens(uss, auth), timeout_s=uss.notify_timeout_s) as notifier:
        while True:
            try:
                stats = await asyncio.to_thread(drain_once, engine, notifier, policy)
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # database down: pause, then retry
                log.warning("outbox round failed (%s); retrying", type(exc).__name__)
                await asyncio.sleep(max(uss.outbox_interval_s, 1.0))
                continue
            if stats.claimed:
                log.info(
                    "outbox: %d delivered, %d to retry, %d failed",
                    stats.delivered,
                    stats.retried,
                    stats.failed,
                )
            else:
                await asyncio.sleep(uss.outbox_interval_s)
