"""F3548 rules of the USS side that need no database: priority and the lifecycle transitions."""

from __future__ import annotations

from app.services.operations.lifecycle import TRANSITIONS
from app.services.uss.foreign_intents import may_conflict


def test_priority_rule_follows_f3548():
    assert may_conflict(5, 3, allow_same=False)  # a higher priority may create a conflict
    assert not may_conflict(3, 5, allow_same=False)  # a lower one may not
    assert not may_conflict(4, 4, allow_same=False)  # same priority: refused by default...
    assert may_conflict(4, 4, allow_same=True)  # ...unless the regulator allows it


def test_lifecycle_transitions():
    assert TRANSITIONS["Accepted"] == {"Activated"}
    assert TRANSITIONS["Activated"] == {"Nonconforming", "Contingent"}
    assert TRANSITIONS["Nonconforming"] == {"Activated", "Contingent"}
    assert TRANSITIONS["Contingent"] == set()  # Contingent must end (DELETE)
