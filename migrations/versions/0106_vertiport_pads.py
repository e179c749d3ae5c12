"""Vertiport pads: one row per take-off or landing slot, and an exclusion constraint against double booking.

* ``pad_slots``: ``operation_id`` holds pad ``pad`` (1-based) of vertiport ``vertiport_id`` over ``during``
  (a closed-open ``tstzrange``) for its take-off (``movement = 'departure'``) or landing (``'arrival'``).
  ``kind`` follows the volumes: ``reservation`` for the stored route, ``contract`` for the accepted one
  (an accepted operation with a pending re-plan holds both until the new contract commits).
* ``pad_slots_no_double_booking``: no two operations hold one pad of one vertiport over overlapping
  ranges (``btree_gist``). One operation's own reservation and contract may overlap.

Revision ID: 0106
Revises: 0105
"""

from alembic import op

revision = "0106"
down_revision = "0105"
branch_labels = None
depends_on = None

UPGRADE = """
CREATE EXTENSION IF NOT EXISTS btree_gist;

CREATE TABLE pad_slots (
    id bigserial PRIMARY KEY,
    operation_id uuid NOT NULL REFERENCES operations (id) ON DELETE CASCADE,
    vertiport_id text NOT NULL,
    pad integer NOT NULL CHECK (pad >= 1),
    movement text NOT NULL CHECK (movement IN ('departure', 'arrival')),
    kind text NOT NULL CHECK (kind IN ('reservation', 'contract')),
    during tstzrange NOT NULL CHECK (NOT isempty(during)),
    seq bigint NOT NULL,
    CONSTRAINT pad_slots_no_double_booking EXCLUDE USING gist (
        vertiport_id WITH =, pad WITH =, during WITH &&, operation_id WITH <>
    )
);
CREATE INDEX pad_slots_operation_idx ON pad_slots (operation_id);
"""

DOWNGRADE = """
DROP TABLE IF EXISTS pad_slots;
"""


def upgrade() -> None:
    op.execute(UPGRADE)


def downgrade() -> None:
    op.execute(DOWNGRADE)
