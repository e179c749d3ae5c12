"""Airspace changes after acceptance: route versions, change propagation, modifications (issue 14).

* ``operations.route_version``: bumped on every (re-)plan of the route; the contract job carries the
  version it simulates and the commit compares it with the stored one. ``contract_route_version`` is
  the version the committed contract was made for. ``route_stale``: the stored route meets a change
  (a new constraint or NFZ) and must be re-planned before its contract is simulated.
* A pending re-plan of an Accepted operation (its old contract stays valid and reserved until the new
  one commits): ``replan_cause`` ('constraint', 'airspace' or 'modification'), ``replan_constraint_id``
  (the constraint that caused it), ``replan_reason`` (in words), ``replan_at``, and ``replan_previous``,
  the intent, route and priority to restore when a modification cannot be contracted.
* An Activated operation met by a change is flagged, not moved: ``flagged_reason``, ``flagged_at``,
  ``flagged_constraint_id``.
* ``airspace_changes``: one row per constraint created, changed or deleted and per airspace import, with
  the operations it met and what was done to each (``affected``: [{"operation_id", "state", "action"}]).
* Indexes for the one PostGIS query "every Planned, Accepted or Activated operation whose volumes meet
  the change": volumes already have the 4D GiST on (footprint, during, kind) (0003); here a GiST on the
  active constraints (polygon, during) for the commit check's lookup by OV, a GiST on NFZ polygons for
  an import's query, and a partial btree on operations' live states for the join.

Revision ID: 0103
Revises: 0102
"""

from alembic import op

revision = "0103"
down_revision = "0102"
branch_labels = None
depends_on = None

UPGRADE = """
ALTER TABLE operations
    ADD COLUMN route_version integer NOT NULL DEFAULT 1,
    ADD COLUMN contract_route_version integer,
    ADD COLUMN route_stale boolean NOT NULL DEFAULT false,
    ADD COLUMN replan_cause text
        CONSTRAINT operations_replan_cause CHECK (replan_cause IN ('constraint', 'airspace', 'modification')),
    ADD COLUMN replan_constraint_id uuid,
    ADD COLUMN replan_reason text,
    ADD COLUMN replan_at timestamptz,
    ADD COLUMN replan_previous jsonb,
    ADD COLUMN flagged_reason text,
    ADD COLUMN flagged_at timestamptz,
    ADD COLUMN flagged_constraint_id uuid;
CREATE INDEX operations_live_idx ON operations (state, id)
    WHERE state IN ('Planned', 'Accepted', 'Activated');

CREATE INDEX constraints_active_gist ON constraints USING gist (polygon, during) WHERE deleted_at IS NULL;
CREATE INDEX nfzs_polygon_gist ON nfzs USING gist (polygon);

CREATE TABLE airspace_changes (
    id bigserial PRIMARY KEY,
    kind text NOT NULL CONSTRAINT airspace_changes_kind
        CHECK (kind IN ('constraint_created', 'constraint_changed', 'constraint_deleted',
                        'airspace_imported')),
    constraint_id uuid,
    airspace_version integer,
    affected jsonb NOT NULL DEFAULT '[]'::jsonb,
    created_at timestamptz NOT NULL DEFAULT now()
);
CREATE INDEX airspace_changes_constraint_idx ON airspace_changes (constraint_id, id);
"""

DOWNGRADE = """
DROP TABLE IF EXISTS airspace_changes;
DROP INDEX IF EXISTS nfzs_polygon_gist;
DROP INDEX IF EXISTS constraints_active_gist;
DROP INDEX IF EXISTS operations_live_idx;
ALTER TABLE operations
    DROP COLUMN IF EXISTS route_version,
    DROP COLUMN IF EXISTS contract_route_version,
    DROP COLUMN IF EXISTS route_stale,
    DROP COLUMN IF EXISTS replan_cause,
    DROP COLUMN IF EXISTS replan_constraint_id,
    DROP COLUMN IF EXISTS replan_reason,
    DROP COLUMN IF EXISTS replan_at,
    DROP COLUMN IF EXISTS replan_previous,
    DROP COLUMN IF EXISTS flagged_reason,
    DROP COLUMN IF EXISTS flagged_at,
    DROP COLUMN IF EXISTS flagged_constraint_id;
"""


def upgrade() -> None:
    op.execute(UPGRADE)


def downgrade() -> None:
    op.execute(DOWNGRADE)
