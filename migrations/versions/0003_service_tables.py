"""Service tables: airspaces, NFZs, vertiports, constraints, operations, volumes, the airspace lock row.

Revision ID: 0003
Revises: 0002
"""

from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None

UPGRADE = """
CREATE TABLE airspaces (
    id serial PRIMARY KEY,
    name text NOT NULL,
    description text NOT NULL DEFAULT '',
    scenario jsonb NOT NULL,
    clearance_m double precision NOT NULL,
    bounds geometry(Polygon, 4326) NOT NULL,
    imported_at timestamptz NOT NULL DEFAULT now()
);

CREATE TABLE airspace_state (
    id smallint PRIMARY KEY CONSTRAINT airspace_state_singleton CHECK (id = 1),
    seq bigint NOT NULL DEFAULT 0,
    airspace_version integer NOT NULL DEFAULT 0,
    airspace_id integer REFERENCES airspaces (id),
    updated_at timestamptz NOT NULL DEFAULT now()
);
INSERT INTO airspace_state (id) VALUES (1);

CREATE TABLE nfzs (
    id serial PRIMARY KEY,
    airspace_id integer NOT NULL REFERENCES airspaces (id) ON DELETE CASCADE,
    nfz_id text NOT NULL,
    name text NOT NULL,
    polygon geometry(Polygon, 4326) NOT NULL,
    altitude_lower_m double precision,
    altitude_upper_m double precision,
    during tstzrange
);

CREATE TABLE vertiports (
    airspace_id integer NOT NULL REFERENCES airspaces (id) ON DELETE CASCADE,
    vertiport_id text NOT NULL,
    name text NOT NULL,
    location geometry(Point, 4326) NOT NULL,
    PRIMARY KEY (airspace_id, vertiport_id)
);

CREATE TABLE constraints (
    id uuid PRIMARY KEY,
    name text NOT NULL,
    owner text NOT NULL,
    polygon geometry(Polygon, 4326) NOT NULL,
    altitude_lower_m double precision,
    altitude_upper_m double precision,
    during tstzrange NOT NULL,
    created_at timestamptz NOT NULL DEFAULT now(),
    deleted_at timestamptz,
    seq bigint NOT NULL
);
CREATE INDEX constraints_seq_idx ON constraints (seq);

CREATE TABLE operations (
    id uuid PRIMARY KEY,
    owner text NOT NULL,
    state text NOT NULL,
    ovn text NOT NULL,
    version integer NOT NULL DEFAULT 1,
    priority integer NOT NULL DEFAULT 0,
    intent jsonb NOT NULL,
    origin_ref text,
    destination_ref text,
    origin geometry(Point, 4326) NOT NULL,
    destination geometry(Point, 4326) NOT NULL,
    earliest_departure timestamptz NOT NULL,
    latest_departure timestamptz NOT NULL,
    cruise_speed_mps double precision NOT NULL,
    aircraft_type text NOT NULL,
    altitude_lower_m double precision NOT NULL,
    altitude_upper_m double precision NOT NULL,
    monte_carlo jsonb NOT NULL,
    route geometry(LineString, 4326),
    route_times jsonb,
    departure timestamptz,
    arrival timestamptz,
    length_m double precision,
    job_id bigint,
    job_stage text,
    job_progress integer NOT NULL DEFAULT 0,
    replans integer NOT NULL DEFAULT 0,
    rejection_reason text,
    created_at timestamptz NOT NULL DEFAULT now(),
    updated_at timestamptz NOT NULL DEFAULT now(),
    decided_at timestamptz,
    deadline_at timestamptz NOT NULL,
    seq bigint NOT NULL
);
CREATE INDEX operations_seq_idx ON operations (seq);
CREATE INDEX operations_state_idx ON operations (state);
CREATE INDEX operations_job_idx ON operations (job_id);

CREATE TABLE volumes (
    id bigserial PRIMARY KEY,
    operation_id uuid NOT NULL REFERENCES operations (id) ON DELETE CASCADE,
    kind text NOT NULL CONSTRAINT volumes_kind CHECK (kind IN ('contract', 'reservation')),
    ordinal integer NOT NULL,
    footprint geometry(Polygon, 4326) NOT NULL,
    during tstzrange NOT NULL,
    altitude_lower_m double precision NOT NULL,
    altitude_upper_m double precision NOT NULL,
    ellipses jsonb NOT NULL DEFAULT '[]'::jsonb,
    seq bigint NOT NULL,
    CONSTRAINT volumes_altitudes CHECK (altitude_lower_m < altitude_upper_m)
);
-- The 4D index: footprint and time range together (btree_gist adds the scalar kind to the same GiST).
CREATE INDEX volumes_4d_gist ON volumes USING gist (footprint, during, kind);
CREATE INDEX volumes_operation_idx ON volumes (operation_id);
"""


def upgrade() -> None:
    op.execute(UPGRADE)


def downgrade() -> None:
    for table in (
        "volumes",
        "operations",
        "constraints",
        "vertiports",
        "nfzs",
        "airspace_state",
        "airspaces",
    ):
        op.execute(f"DROP TABLE IF EXISTS {table} CASCADE")
