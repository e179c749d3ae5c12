"""Vertiport pads: take-off and landing slots, and the book of those already taken.

A vertiport has ``pads`` pads (FATOs). One take-off or landing holds one pad for ``movement_s`` seconds:

* a departure at ``t`` holds a pad at its origin over ``[t, t + movement_s)``;
* an arrival whose ETA band at the destination is ``[early, late]`` holds a pad there over
  ``[early, late + movement_s)`` (it may land at any time in the band and then holds the pad).

Intervals are half-open, POSIX seconds, so a departure at ``t + movement_s`` follows one at ``t``. With one
pad this is the paper's "origin occupied" rule, per movement. :class:`PadBook` keeps the booked slots
per vertiport and pad and answers the free-pad query; :class:`PadGate` is the check the departure
scheduler asks per departure slot and on the found route's arrival band. Pure: no I/O.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

DEPARTURE = "departure"
ARRIVAL = "arrival"


@dataclass(frozen=True)
class PadSpec:
    """A vertiport's pads: how many, and how long one movement holds one (seconds)."""

    pads: int
    movement_s: float


@dataclass(frozen=True)
class PadSlot:
    """One booked movement: ``pad`` (1-based) of ``vertiport_id`` over [start, end) POSIX seconds, by
    ``owner`` (an operation id); ``movement`` is :data:`DEPARTURE` or :data:`ARRIVAL`."""

    vertiport_id: str
    pad: int
    start: float
    end: float
    movement: str
    owner: str

    def overlaps(self, start: float, end: float) -> bool:
        return self.start < end and start < self.end


def departure_interval(departure: float, movement_s: float) -> tuple[float, float]:
    """[departure, departure + movement_s) (POSIX s)."""
    return float(departure), float(departure) + float(movement_s)


def arrival_interval(early: float, late: float, movement_s: float) -> tuple[float, float]:
    """The ETA band [early, late] at the destination widened by the landing's pad time (POSIX s)."""
    return float(early), float(late) + float(movement_s)


@dataclass
class _Pad:
    starts: list[float] = field(default_factory=list)  # sorted
    slots: list[PadSlot] = field(default_factory=list)  # in the order of starts

    def add(self, slot: PadSlot) -> None:
        i = bisect.bisect_right(self.starts, slot.start)
        self.starts.insert(i, slot.start)
        self.slots.insert(i, slot)

    def busy(self, start: float, end: float, exclude: str | None, longest: float) -> bool:
        """True when a slot of another owner overlaps [start, end); ``longest`` bounds slot lengths."""
        lo = bisect.bisect_left(self.starts, start - longest)
        hi = bisect.bisect_left(self.starts, end)
        return any(s.owner != exclude and s.overlaps(start, end) for s in self.slots[lo:hi])


class PadBook:
    """The booked pad slots of every vertiport (one process's copy; not thread-safe by itself).

    ``specs`` maps vertiport ids to their :class:`PadSpec`; slots of vertiports not in it, or on pads
    beyond a vertiport's count (after an airspace change lowered it), are kept but free no pad.
    """

    def __init__(self, specs: Mapping[str, PadSpec]) -> None:
        self.specs = dict(specs)
        self._pads: dict[tuple[str, int], _Pad] = {}
        self._by_owner: dict[str, list[PadSlot]] = {}
        self._longest = 0.0

    def add(self, slots: Iterable[PadSlot]) -> None:
        for s in slots:
            self._pads.setdefault((s.vertiport_id, s.pad), _Pad()).add(s)
            self._by_owner.setdefault(s.owner, []).append(s)
            self._longest = max(self._longest, s.end - s.start)

    def remove(self, owner: str) -> None:
        """Forget every slot of ``owner``."""
        for s in self._by_owner.pop(owner, []):
            pad = self._pads[(s.vertiport_id, s.pad)]
            i = pad.slots.index(s)
            del pad.slots[i]
            del pad.starts[i]

    def of(self, owner: str) -> list[PadSlot]:
        return list(self._by_owner.get(owner, []))

    def slots(self, vertiport_id: str, start: float, end: float) -> list[PadSlot]:
        """Every slot at the vertiport overlapping [start, end), by start time."""
        out = [
            s
            for (vid, _), pad in self._pads.items()
            if vid == vertiport_id
            for s in pad.slots
            if s.overlaps(start, end)
        ]
        return sorted(out, key=lambda s: (s.start, s.pad))

    def free_pad(self, vertiport_id: str, start: float, end: float, exclude: str | None = None) -> int | None:
        """The lowest pad of the vertiport free over [start, end) (slots of ``exclude`` ignored); None when
        every pad is taken. A vertiport the book does not know needs no pad: 0."""
        spec = self.specs.get(vertiport_id)
        if spec is None:
            return 0
        for pad in range(1, spec.pads + 1):
            booked = self._pads.get((vertiport_id, pad))
            if booked is None or not booked.busy(start, end, exclude, self._longest):
                return pad
        return None

    def movements(
        self,
        origin: str | None,
        destination: str | None,
        departure: float,
        arrival_band: tuple[float, float] | None,
    ) -> list[tuple[str, str, float, float]]:
        """(vertiport, movement, start, end) of the pad-holding movements of a flight; the arrival only
        when its ETA band is known. Endpoints that are no vertiport of the book hold nothing."""
        out = []
        if origin is not None and origin in self.specs:
            out.append((origin, DEPARTURE, *departure_interval(departure, self.specs[origin].movement_s)))
        if arrival_band is not None and destination is not None and destination in self.specs:
            m = self.specs[destination].movement_s
            out.append((destination, ARRIVAL, *arrival_interval(arrival_band[0], arrival_band[1], m)))
        return out

    def assign(
        self,
        owner: str,
        origin: str | None,
        destination: str | None,
        departure: float,
        arrival_band: tuple[float, float],
        exclude: str | None = None,
    ) -> list[PadSlot] | str:
        """The slots a flight would hold (lowest free pad each), or the reason naming the vertiport when
        a movement finds every pad taken. Books nothing."""
        out = []
        for vid, movement, start, end in self.movements(origin, destination, departure, arrival_band):
            pad = self.free_pad(vid, start, end, exclude)
            if pad is None:
                return busy_reason(vid, movement, start, end, self.specs[vid].pads)
            out.append(PadSlot(vid, pad, start, end, movement, owner))
        return out


def busy_reason(vertiport_id: str, movement: str, start: float, end: float, pads: int) -> str:
    what = "take-off" if movement == DEPARTURE else "landing"
    return (
        f"no free pad at vertiport {vertiport_id!r} for the {what} over {end - start:.0f} s "
        f"(all {pads} pad(s) booked)"
    )


@dataclass(frozen=True)
class PadGate:
    """The scheduler's slot check: ``gate(departure, None)`` before a search (the take-off),
    ``gate(departure, (early, late))`` on a found route's ETA band at the destination (the landing).
    Returns None when free, else the reason naming the vertiport."""

    book: PadBook
    origin: str | None
    destination: str | None
    exclude: str | None = None

    def __call__(self, departure: float, arrival_band: tuple[float, float] | None) -> str | None:
        for vid, movement, start, end in self.book.movements(
            self.origin, None if arrival_band is None else self.destination, departure, arrival_band
        ):
            if arrival_band is not None and movement == DEPARTURE:
                continue  # checked before the search
            if self.book.free_pad(vid, start, end, self.exclude) is None:
                return busy_reason(vid, movement, start, end, self.book.specs[vid].pads)
        return None

    @property
    def active(self) -> bool:
        """False when neither endpoint is a vertiport of the book (nothing to check)."""
        specs = self.book.specs
        return (self.origin in specs) or (self.destination in specs)
