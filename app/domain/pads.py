"""Vertiport pads: take-off and landing slots, and the book of those already taken.

A vertiport has ``pads`` pads (FATOs). One take-off or landing holds one pad for ``movement_s`` seconds:

* a departure at ``t`` holds a pad at its origin over ``[t, t + movement_s)``;
* an arrival whose ETA band at the destination is ``[early, late]`` holds a pad there over
  ``[early, late + movement_s)`` (it may land at any time in the band and then holds the pad).

Intervals are half-open, POSIX seconds, so a departure at ``t + movement_s`` follows one at ``t``. With one
pad this is the paper's "origin occupied" rule, per movement.

Pads have places (:func:`pad_layout`, local metres): with a vertiport's ``pad_spacing_m`` > 0 its pads
lie on a square grid of that spacing centred on it, so flights on different pads are apart in space as
well as in the book, and a flight takes off from and lands on the place of its pad; with spacing 0
(the default) every pad is at the vertiport's point. A route's pad is the pad at its end point
(:meth:`PadBook.pads_at`); :class:`PadChooser` picks, per departure slot, the pads a search should
aim for. :class:`PadBook` keeps the booked slots
per vertiport and pad and answers the free-pad query; :class:`PadGate` is the check the departure
scheduler asks per departure slot and on the found route's arrival band. Pure: no I/O.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field

DEPARTURE = "departure"
ARRIVAL = "arrival"


Point = tuple[float, float]
PAD_MATCH_M = 0.5  # an end point this close to a pad's place is on that pad (local metres)


def pad_layout(center: Point, pads: int, spacing_m: float, columns: int | None = None) -> tuple[Point, ...]:
    """Places (local metres) of pads 1..pads: a grid of ``spacing_m`` with ``columns`` pads a row
    (east-west; default ceil(sqrt(pads)), a square) centred on ``center``, row by row from the
    south-west; all at ``center`` when the spacing is 0 or there is one pad."""
    if pads <= 1 or spacing_m <= 0:
        return tuple((float(center[0]), float(center[1])) for _ in range(max(pads, 1)))
    cols = min(columns or math.ceil(math.sqrt(pads)), pads)
    rows = math.ceil(pads / cols)
    out = []
    for k in range(pads):
        r, c = divmod(k, cols)
        dx, dy = (c - (cols - 1) / 2) * spacing_m, (r - (rows - 1) / 2) * spacing_m
        out.append((center[0] + dx, center[1] + dy))
    return tuple(out)


@dataclass(frozen=True)
class PadSpec:
    """A vertiport's pads: how many, how long one movement holds one (seconds), and their places
    (local metres, pad 1 first; empty: all at the vertiport's point)."""

    pads: int
    movement_s: float
    positions: tuple[Point, ...] = ()

    @property
    def spread(self) -> bool:
        """True when the pads are at different places."""
        return len(set(self.positions)) > 1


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

    def pads_at(self, vertiport_id: str, xy: Sequence[float] | None) -> list[int]:
        """The pads a flight ending at ``xy`` (local metres) may use: the pad at that place when the
        vertiport's pads are spread, else (or with ``xy`` None, or at no pad's place) every pad."""
        spec = self.specs.get(vertiport_id)
        if spec is None:
            return []
        every = list(range(1, spec.pads + 1))
        if xy is None or not spec.spread:
            return every
        near = [k + 1 for k, p in enumerate(spec.positions) if math.dist(p, xy) <= PAD_MATCH_M]
        return near or every

    def is_free(self, vertiport_id: str, pad: int, start: float, end: float, exclude: str | None) -> bool:
        booked = self._pads.get((vertiport_id, pad))
        return booked is None or not booked.busy(start, end, exclude, self._longest)

    def free_pad(
        self,
        vertiport_id: str,
        start: float,
        end: float,
        exclude: str | None = None,
        xy: Sequence[float] | None = None,
    ) -> int | None:
        """The lowest pad of the vertiport free over [start, end) (slots of ``exclude`` ignored) among
        those at ``xy`` (:meth:`pads_at`); None when every one is taken. A vertiport the book does not
        know needs no pad: 0."""
        spec = self.specs.get(vertiport_id)
        if spec is None:
            return 0
        for pad in self.pads_at(vertiport_id, xy):
            if self.is_free(vertiport_id, pad, start, end, exclude):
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
        ends: tuple[Point, Point] | None = None,
    ) -> list[PadSlot] | str:
        """The slots a flight would hold (lowest free pad each, among those at its end points ``ends``
        (origin, destination; local metres) when pads are spread), or the reason naming the vertiport
        when a movement finds every pad taken. Books nothing."""
        out = []
        for vid, movement, start, end in self.movements(origin, destination, departure, arrival_band):
            xy = None if ends is None else ends[0] if movement == DEPARTURE else ends[1]
            pad = self.free_pad(vid, start, end, exclude, xy)
            if pad is None:
                return busy_reason(vid, movement, start, end, self.pads_at(vid, xy), self.specs[vid].pads)
            out.append(PadSlot(vid, pad, start, end, movement, owner))
        return out


def busy_reason(vertiport_id: str, movement: str, start: float, end: float, pads: list[int], of: int) -> str:
    """Why a movement finds no pad: ``pads`` were the candidates, of ``of`` at the vertiport."""
    what = "take-off" if movement == DEPARTURE else "landing"
    which = f"all {of} pad(s) booked" if len(pads) == of else f"pad {', '.join(map(str, pads))} booked"
    return f"no free pad at vertiport {vertiport_id!r} for the {what} over {end - start:.0f} s ({which})"


Ends = tuple[Point, Point]  # a flight's (origin, destination), local metres


@dataclass(frozen=True)
class PadGate:
    """The scheduler's slot check: ``gate(departure, None, ends)`` before a search (the take-off),
    ``gate(departure, (early, late), ends)`` on a found route's ETA band at the destination (the
    landing); ``ends``: the flight's end points (local metres), which name its pads when they are
    spread (None: any pad). Returns None when free, else the reason naming the vertiport."""

    book: PadBook
    origin: str | None
    destination: str | None
    exclude: str | None = None

    def __call__(
        self, departure: float, arrival_band: tuple[float, float] | None, ends: Ends | None = None
    ) -> str | None:
        for vid, movement, start, end in self.book.movements(
            self.origin, None if arrival_band is None else self.destination, departure, arrival_band
        ):
            if arrival_band is not None and movement == DEPARTURE:
                continue  # checked before the search
            xy = None if ends is None else ends[0] if movement == DEPARTURE else ends[1]
            if self.book.free_pad(vid, start, end, self.exclude, xy) is None:
                return busy_reason(
                    vid, movement, start, end, self.book.pads_at(vid, xy), self.book.specs[vid].pads
                )
        return None

    @property
    def active(self) -> bool:
        """False when neither endpoint is a vertiport of the book (nothing to check)."""
        specs = self.book.specs
        return (self.origin in specs) or (self.destination in specs)


@dataclass(frozen=True)
class PadChooser:
    """The end points a search aims for at each departure slot, when a vertiport's pads are spread.

    * Origin: of the pads free in the book for the take-off and ``free(place, t0, t1)`` (clear of
      everyone else's volumes, the planner's test) over [departure, departure + ``hold_s``], the one
      nearest the destination (the shorter way, over fewer other pads); none closes the slot.
    * Destination: of the pads free in the book and in space over the arrival band estimated from
      ``eta(origin place)`` (earliest, latest seconds after departure), the one nearest the origin;
      the nearest free in the book when none is free in both (the search and the landing check
      decide).

    Endpoints at no vertiport with spread pads stay ``default``. Returns (origin, destination) or the
    reason the slot is closed."""

    book: PadBook
    origin: str | None
    destination: str | None
    default: Ends
    free: Callable[[Point, float, float], bool]
    eta: Callable[[Point], tuple[float, float]]
    hold_s: float
    exclude: str | None = None

    def _spread(self, vid: str | None) -> PadSpec | None:
        spec = self.book.specs.get(vid) if vid is not None else None
        return spec if spec is not None and spec.spread else None

    @property
    def active(self) -> bool:
        return self._spread(self.origin) is not None or self._spread(self.destination) is not None

    def __call__(self, departure: float) -> Ends | str:
        o, d = self.default
        spec = self._spread(self.origin)
        if spec is not None and self.origin is not None:
            start, end = departure_interval(departure, spec.movement_s)
            places = sorted(  # nearest the destination first: the shorter way, over fewer pads
                (
                    spec.positions[k - 1]
                    for k in range(1, spec.pads + 1)
                    if self.book.is_free(self.origin, k, start, end, self.exclude)
                ),
                key=lambda p: math.dist(p, d),
            )
            clear = next((p for p in places if self.free(p, departure, departure + self.hold_s)), None)
            if clear is None:
                what = "booked or occupied" if places else "booked"
                return f"every pad of vertiport {self.origin!r} is {what} at the departure"
            o = clear
        spec = self._spread(self.destination)
        if spec is not None and self.destination is not None:
            early, late = self.eta(o)
            start, end = arrival_interval(departure + early, departure + late, spec.movement_s)
            booked_free = sorted(  # nearest the origin first
                (
                    spec.positions[k - 1]
                    for k in range(1, spec.pads + 1)
                    if self.book.is_free(self.destination, k, start, end, self.exclude)
                ),
                key=lambda p: math.dist(p, o),
            )
            t0, t1 = departure + early, departure + late + self.hold_s
            d = next((p for p in booked_free if self.free(p, t0, t1)), booked_free[0] if booked_free else d)
        return o, d
