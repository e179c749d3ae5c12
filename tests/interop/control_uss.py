"""The qualifier's control USS, notifying the service of its operational intent with InterUSS's own F3548
client (``monitoring.monitorlib.clients.scd.notify_operational_intent_details_changed``), as a peer USS
would after changing it at the DSS: our ``POST /uss/v1/operational_intents``.

Runs in the interop venv (Python 3.13, ``interuss-monitoring``), never in the service's Python.
"""

from __future__ import annotations

import uuid

from monitoring.monitorlib.clients.scd import notify_operational_intent_details_changed
from monitoring.monitorlib.fetch import Query
from monitoring.monitorlib.infrastructure import AuthAdapter, UTMClientSession
from uas_standards.astm.f3548.v21 import api as f3548


class ControlUss:
    """A peer USS (``manager``) whose intents reach the service as F3548 notifications."""

    def __init__(self, base_url: str, adapter: AuthAdapter, timeout_s: float, manager: str) -> None:
        self.base_url = base_url
        self.session = UTMClientSession(base_url, adapter, timeout_s)
        self.manager = manager
        self.versions: dict[str, int] = {}

    def _subscriptions(self, index: int) -> list[f3548.SubscriptionState]:
        return [f3548.SubscriptionState(subscription_id=str(uuid.uuid4()), notification_index=index)]

    def notify(self, intent_id: str, volumes: list[f3548.Volume4D], priority: int) -> Query:
        """Our service told of the intent (created, or a new version); raises their QueryError unless 2xx."""
        version = self.versions.get(intent_id, 0) + 1
        self.versions[intent_id] = version
        ref = f3548.OperationalIntentReference(
            id=intent_id,
            manager=self.manager,
            uss_availability=f3548.UssAvailabilityState.Normal,
            version=version,
            state=f3548.OperationalIntentState.Accepted,
            ovn=f"ovn-{intent_id}-{version}",  # utm.yaml: 16 to 128 characters
            time_start=min((v.time_start for v in volumes), key=lambda t: t.value.datetime),
            time_end=max((v.time_end for v in volumes), key=lambda t: t.value.datetime),
            uss_base_url="https://control-uss.example.com",
            subscription_id=str(uuid.uuid4()),
        )
        update = f3548.PutOperationalIntentDetailsParameters(
            operational_intent_id=intent_id,
            operational_intent=f3548.OperationalIntent(
                reference=ref,
                details=f3548.OperationalIntentDetails(
                    volumes=volumes, off_nominal_volumes=[], priority=priority
                ),
            ),
            subscriptions=self._subscriptions(version),
        )
        return notify_operational_intent_details_changed(self.session, self.base_url, update)

    def remove(self, intent_id: str) -> Query:
        """Our service told the intent is gone (no ``operational_intent``)."""
        version = self.versions.pop(intent_id, 0) + 1
        update = f3548.PutOperationalIntentDetailsParameters(
            operational_intent_id=intent_id, subscriptions=self._subscriptions(version)
        )
        return notify_operational_intent_details_changed(self.session, self.base_url, update)
