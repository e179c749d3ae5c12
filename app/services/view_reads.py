"""What an :class:`~app.services.airspace_view.AirspaceView` reads from the database into its occupancy.

The live operations' volumes (local-frame obstacles, each contract volume with its middle ellipse only)
and pad slots, the changes since a sequence number, and other USSs' intents. Frames: the airspace's
local metres; times POSIX seconds.
"""

from __future__ import annotations

from app.domain.geo import LocalFrame
from app.domain.occupancy import OccupancyIndex
from app.domain.pads import PadBook, PadSpec
from app.services.conversions import FOREIGN_PREFIX, foreign_obstacles, obstacles_by_owner
from app.services.ports import UnitOfWork


def live_occupancy(
    uow: UnitOfWork, frame: LocalFrame, bin_s: float, specs: dict[str, PadSpec], now: float
) -> tuple[OccupancyIndex, PadBook]:
    """Every live operation's volumes that end after ``now`` and its pad slots, and the other USSs'
    intents (the partitions of the past are not read: a rebuild's time does not grow with history)."""
    index = OccupancyIndex(bin_s=bin_s)
    live = uow.operations.live_ids()
    volumes = uow.volumes.for_operations(live, ending_after=now, middle_ellipse=True)
    for owner, obs in obstacles_by_owner(volumes, frame):
        index.add(owner, obs)
    book = PadBook(specs)
    for slots in uow.pads.for_operations(live).values():
        book.add(slots)
    sync_foreign(uow, index, frame, None)  # other USSs' intents (issue 5)
    return index, book


def apply_operation_changes(
    uow: UnitOfWork, index: OccupancyIndex, book: PadBook, frame: LocalFrame, since_seq: int
) -> None:
    """The operations (and foreign intents) changed since ``since_seq``: their volumes and pad slots
    replaced, or removed when they are no longer live."""
    changed = uow.operations.changed_since(since_seq)
    live = [op_id for op_id, st in changed if st.live]
    for op_id, st in changed:
        book.remove(str(op_id))
        if not st.live:
            index.remove(str(op_id))
    for owner, obs in obstacles_by_owner(uow.volumes.for_operations(live, middle_ellipse=True), frame):
        index.add(owner, obs)
    for slots in uow.pads.for_operations(live).values():
        book.add(slots)
    sync_foreign(uow, index, frame, since_seq)


def sync_foreign(uow: UnitOfWork, index: OccupancyIndex, frame: LocalFrame, since_seq: int | None) -> None:
    """Other USSs' intents as obstacles ``foreign:<id>``: all live ones, or those changed since a seq."""
    repo = uow.foreign_intents
    records = repo.live() if since_seq is None or since_seq < 0 else repo.changed_since(since_seq)
    for rec in records:
        owner = FOREIGN_PREFIX + str(rec.id)
        if rec.deleted:
            index.remove(owner)
        else:
            index.add(owner, foreign_obstacles(rec, frame))
