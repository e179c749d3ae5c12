"""A process's cached view of the shared airspace, kept coherent with the database by a sequence.

Every change planning must see is written under the airspace lock and stamped with the next value of
``airspace_state.seq``; so sequence numbers grow in commit order. Holding the lock, a process reads the
current ``seq`` and applies exactly the rows changed since the ``seq`` it has seen (operations whose
volumes changed, constraints added or deleted). A new airspace version (``PUT /airspace``) rebuilds the
view from scratch. Several API replicas and workers therefore plan against the same picture. A
rebuild reads the live operations' volumes that end after now (the partitions of the past stay unread).
The vertiports' booked pad slots (:class:`~app.domain.pads.PadBook`) follow the operations the same way:
an operation's slots change only in a transaction that stamps it with the sequence.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from uuid import UUID

import shapely

from app.domain.airspace import Airspace, NoFlyZone, parse_scenario
from app.domain.occupancy import OccupancyIndex
from app.domain.pads import PadBook, PadSlot, PadSpec
from app.domain.planning import Planner, PlannerParams
from app.services.conversions import constraint_nfz, obstacles_by_owner
from app.services.errors import NoAirspace
from app.services.ports import UnitOfWork
from app.services.process_ports import Metrics
from app.services.records.airspace import AirspaceState, ConstraintRecord
from app.services.records.operations import VolumeRecord
from app.services.view_reads import apply_operation_changes, live_occupancy
from app.settings import PlanningSettings

# a view this many changes behind reads the live occupancy afresh instead of change by change: each
# change costs a query and the removal of its owner's old obstacles, a reload one pass over what is live
# (on the metro at ~800 live, 5 catch-up syncs of a contract worker took 13.8 s each, a reload 0.7 s)
RELOAD_AFTER_CHANGES = 64


@dataclass
class _Loaded:
    version: int
    base: Airspace
    clearance_m: float


class AirspaceView:
    """Airspace + constraints + occupancy index + planner of one process (thread-safe)."""

    def __init__(
        self,
        settings: PlanningSettings,
        metrics: Metrics | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.settings = settings
        self.metrics = metrics  # told each rebuild's and sync's seconds
        self.clock = clock  # POSIX s: "now" for the rebuild (a benchmark simulates it)
        self.mutex = threading.RLock()
        # the constraints alone (a zones-only sync takes only this one, so that a contract commit never
        # waits for a search or a catch-up that holds the mutex); order: mutex, then zones_mutex. The
        # constraints dict is replaced, never changed in place: a reader iterates the one it took.
        self.zones_mutex = threading.RLock()
        self._loaded: _Loaded | None = None
        self._constraints: dict[UUID, ConstraintRecord] = {}
        self._seq = -1  # the change sequence the occupancy and pads stand at
        self._zones_seq = -1  # the one the constraints stand at (>= _seq: a zones-only sync moves it alone)
        self._index: OccupancyIndex | None = None
        self._pads: PadBook | None = None
        self._planner: Planner | None = None
        self._planner_key: tuple[int, frozenset[tuple[UUID, int]]] | None = None

    # -- coherence ---------------------------------------------------------------------------------
    def invalidate(self) -> None:
        """Forget everything (after a failed transaction that may have touched the index)."""
        with self.mutex, self.zones_mutex:
            self._loaded = None
            self._seq = -1
            self._zones_seq = -1
            self._index = None
            self._pads = None
            self._planner = None
            self._planner_key = None

    def sync(self, uow: UnitOfWork, state: AirspaceState, occupancy: bool = True) -> None:
        """Bring the view up to ``state`` (the caller holds the airspace lock, or accepts a snapshot).

        ``occupancy=False``: only the active constraints (what a contract commit proves against), not
        the others' volumes and pad slots, which only planning reads (a contract worker plans only to
        re-plan); the next full sync applies what it skipped. It takes only ``zones_mutex``, and when
        the loaded airspace version is not the state's it leaves the view alone: the caller compares
        :attr:`airspace_version` and syncs in full (:meth:`ServiceContext.sync_zones`)."""
        if state.airspace_id is None:
            raise NoAirspace()
        if not occupancy:
            with self.zones_mutex:
                t0 = time.perf_counter()
                loaded = self._loaded
                if loaded is None or loaded.version != state.airspace_version or state.seq <= self._zones_seq:
                    return
                self._apply_constraints(uow, self._zones_seq)
                self._zones_seq = state.seq
            if self.metrics is not None:
                self.metrics.view_synced("constraints", time.perf_counter() - t0)
            return
        with self.mutex:
            t0 = time.perf_counter()
            if self._loaded is None or self._loaded.version != state.airspace_version:
                self._rebuild(uow, state)
                kind = "rebuild"
            elif state.seq - self._seq > RELOAD_AFTER_CHANGES:
                self._reload(uow, state)  # far behind (a contract worker that re-plans now and then)
                kind = "reload"
            elif state.seq != self._seq:
                self._apply_changes(uow, state)
                kind = "changes"
            else:
                return
            if self.metrics is not None:
                self.metrics.view_synced(kind, time.perf_counter() - t0)

    def _apply_constraints(self, uow: UnitOfWork, since_seq: int) -> None:
        """The constraints added or deleted since ``since_seq`` (idempotent: each row as it is now), into
        a new dict."""
        with self.zones_mutex:
            changed = uow.constraints.changed_since(since_seq)
            if not changed:
                return
            constraints = dict(self._constraints)
            for c in changed:
                if c.deleted_at is None:
                    constraints[c.id] = c
                else:
                    constraints.pop(c.id, None)
            self._constraints = constraints

    def _rebuild(self, uow: UnitOfWork, state: AirspaceState) -> None:
        assert state.airspace_id is not None
        stored = uow.airspaces.get(state.airspace_id)
        assert stored is not None, "airspace_state names a stored airspace"
        base = parse_scenario(stored.scenario, stored.clearance_m)
        self._loaded = _Loaded(state.airspace_version, base, stored.clearance_m)
        self._reload(uow, state)
        self._planner = None

    def _reload(self, uow: UnitOfWork, state: AirspaceState) -> None:
        """The constraints, occupancy and pad book read afresh for the loaded airspace version."""
        assert self._loaded is not None
        base = self._loaded.base
        with self.zones_mutex:
            self._constraints = {c.id: c for c in uow.constraints.active()}
            self._zones_seq = max(self._zones_seq, state.seq)
        self._index, self._pads = live_occupancy(
            uow, base.frame, self.settings.bin_s, self.pad_specs(base), self.clock()
        )
        self._seq = state.seq

    def _apply_changes(self, uow: UnitOfWork, state: AirspaceState) -> None:
        assert self._loaded is not None and self._index is not None and self._pads is not None
        frame = self._loaded.base.frame
        index, book = self._index, self._pads
        with self.zones_mutex:
            self._apply_constraints(uow, self._seq)  # _seq <= _zones_seq: covers both
            self._zones_seq = max(self._zones_seq, state.seq)
        apply_operation_changes(uow, index, book, frame, self._seq)
        self._seq = state.seq

    def apply_own(
        self, seq: int, operation_id: UUID, volumes: list[VolumeRecord], slots: list[PadSlot]
    ) -> bool:
        """After this process committed change ``seq`` under the airspace lock, with the view synced to
        ``seq - 1`` under that lock (so it was the only change): put the operation's volumes and pad
        slots in the view as a sync would read them back, and stand at ``seq``. The next sync then reads
        only what others committed since, not this process's own write again. Returns whether it was
        applied (False: the view is elsewhere, and the next sync reads the change from the database).
        The stored form is mimicked: footprints through WKT (how they are written), times in whole
        microseconds (``timestamptz``)."""
        with self.mutex:
            if self._seq != seq - 1 or self._loaded is None or self._index is None or self._pads is None:
                return False
            stored = [
                replace(
                    v,
                    footprint=shapely.from_wkt(v.footprint.wkt),
                    time_start=_as_stored(v.time_start),
                    time_end=_as_stored(v.time_end),
                )
                for v in volumes
            ]
            owner = str(operation_id)
            self._pads.remove(owner)
            for who, obs in obstacles_by_owner({operation_id: stored}, self._loaded.base.frame):
                self._index.add(who, obs)
            self._pads.add([replace(s, start=_as_stored(s.start), end=_as_stored(s.end)) for s in slots])
            self._seq = seq
            with self.zones_mutex:
                self._zones_seq = max(self._zones_seq, seq)  # the change touched no constraint
            return True

    # -- what planning uses ------------------------------------------------------------------------
    @property
    def base_airspace(self) -> Airspace:
        assert self._loaded is not None, "sync() first"
        return self._loaded.base

    @property
    def airspace(self) -> Airspace:
        """The airspace with the active constraints as time-windowed NFZs."""
        base = self.base_airspace
        frame = base.frame
        constraints = self._constraints  # (replaced, never changed in place)
        return base.with_nfzs(constraint_nfz(c, frame) for c in constraints.values())

    @property
    def index(self) -> OccupancyIndex:
        assert self._index is not None, "sync() first"
        return self._index

    @property
    def pads(self) -> PadBook:
        """The vertiports' booked pad slots (empty specs when ``PLANNING_PADS`` is off)."""
        assert self._pads is not None, "sync() first"
        return self._pads

    def pad_specs(self, airspace: Airspace) -> dict[str, PadSpec]:
        """Each vertiport's pads and movement time (its own, else ``PLANNING_PAD_MOVEMENT_S``); none
        when pad scheduling is off."""
        if not self.settings.pads:
            return {}
        default = self.settings.pad_movement_s
        return {
            v.id: PadSpec(v.pads, default if v.movement_s is None else v.movement_s, v.pad_positions)
            for v in airspace.vertiports.values()
        }

    @property
    def seq(self) -> int:
        return self._seq

    @property
    def airspace_version(self) -> int | None:
        """The airspace version loaded (None: nothing loaded yet, or invalidated)."""
        return None if self._loaded is None else self._loaded.version

    @property
    def zones_key(self) -> tuple[int, frozenset[tuple[UUID, int]]]:
        """What the airspace's zones depend on: its version and each active constraint by id and change
        (one changed in place keeps its id, not its sequence number)."""
        assert self._loaded is not None, "sync() first"
        constraints = self._constraints  # (replaced, never changed in place)
        return (self._loaded.version, frozenset((c.id, c.seq) for c in constraints.values()))

    def zones_at(
        self, version: int | None
    ) -> tuple[tuple[int, frozenset[tuple[UUID, int]]], list[NoFlyZone]] | None:
        """(:attr:`zones_key`, the airspace's NFZs and constraints as NFZs) while airspace ``version``
        is loaded, else None; under ``zones_mutex`` only."""
        with self.zones_mutex:
            if version is None or self._loaded is None or self._loaded.version != version:
                return None
            return self.zones_key, list(self.airspace.nfzs)

    def planner(self) -> Planner:
        """The planner for the current airspace and constraints (rebuilt only when they change)."""
        key = self.zones_key
        assert self._loaded is not None
        if self._planner is None or self._planner_key != key:
            st = self.settings
            params = PlannerParams(
                clearance_m=self._loaded.clearance_m,
                separation_m=st.reservation_width_m,
                speed_uncertainty_mps=st.speed_uncertainty_mps,
                along_track_tolerance_m=st.along_track_tolerance_m,
                window_s=st.window_s,
                window_margin_s=st.window_margin_s,
                arrival_tail_s=st.arrival_tail_s,
                quick_weight=st.quick_weight,
                full_weight=st.full_weight,
            )
            self._planner = Planner(self.airspace, params)
            self._planner_key = key
        return self._planner


def _as_stored(t: float) -> float:
    """POSIX seconds as a ``timestamptz`` column gives them back: whole microseconds."""
    return datetime.fromtimestamp(float(t), UTC).timestamp()
