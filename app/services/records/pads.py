"""Pad-slot records: a booked slot with its kind and its operation's owner. Times POSIX seconds."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from app.domain.pads import PadSlot


class SlotKind(StrEnum):
    """Like the volumes: ``reservation`` (the stored route's), ``contract`` (the accepted route's)."""

    RESERVATION = "reservation"
    CONTRACT = "contract"


@dataclass(frozen=True)
class BookedSlot:
    """A slot as stored: ``slot.owner`` is the operation id, ``owner`` its operator (token subject)."""

    slot: PadSlot
    kind: SlotKind
    owner: str
