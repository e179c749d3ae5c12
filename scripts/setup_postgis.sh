#!/usr/bin/env bash
# Bring up a local PostgreSQL 15 + PostGIS 3 for development and CI (Debian 12). Idempotent.
#
#   scripts/setup_postgis.sh [DBNAME]      (default: the database of $DATABASE_URL, else "uam")
#
# - installs the Debian packages postgresql and postgresql-15-postgis-3 when missing (needs root);
# - creates and starts the Debian cluster 15/main with the Debian cluster tools (initdb refuses root);
# - lets the postgres role connect over 127.0.0.1 without a password (trust, localhost only), which is
#   what the default DATABASE_URL postgresql://postgres@127.0.0.1:5432/uam expects;
# - creates the database and the postgis and btree_gist extensions.
# When a PostGIS-capable server already answers on 127.0.0.1:5432 it only creates the database.
set -euo pipefail

PG_VERSION=15
HOST=127.0.0.1
PORT=5432
url="${DATABASE_URL:-postgresql://postgres@127.0.0.1:5432/uam}"
default_db="${url##*/}"
default_db="${default_db%%\?*}"
DBNAME="${1:-${default_db:-uam}}"

log() { echo "setup_postgis: $*" >&2; }


psql_admin() { psql -h "$HOST" -p "$PORT" -U postgres -v ON_ERROR_STOP=1 -qAt "$@"; }

have_postgis_packages() {
    dpkg-query -W -f='${Status}' "postgresql-${PG_VERSION}-postgis-3" 2>/dev/null | grep -q "install ok installed"
}

if ! have_postgis_packages || ! command -v pg_ctlcluster >/dev/null 2>&1; then
    if pg_isready -q -h "$HOST" -p "$PORT" 2>/dev/null && psql_admin -d postgres \
        -c "SELECT 1 FROM pg_available_extensions WHERE name = 'postgis'" 2>/dev/null | grep -q 1; then
        log "a PostGIS-capable server already runs on $HOST:$PORT"
    else
        if [ "$(id -u)" != 0 ]; then
            log "PostgreSQL ${PG_VERSION} + PostGIS are missing; run this script as root to install them"
            exit 1
        fi
        log "installing postgresql and postgresql-${PG_VERSION}-postgis-3"
        export DEBIAN_FRONTEND=noninteractive
        apt-get update -qq
        apt-get install -y -qq postgresql "postgresql-${PG_VERSION}" "postgresql-${PG_VERSION}-postgis-3" >/dev/null
    fi
fi

if ! pg_isready -q -h "$HOST" -p "$PORT" 2>/dev/null; then
    if ! pg_lsclusters -h 2>/dev/null | awk '{print $1"/"$2}' | grep -qx "${PG_VERSION}/main"; then
        log "creating cluster ${PG_VERSION}/main"
        pg_createcluster "$PG_VERSION" main --port "$PORT" >/dev/null
    fi
    hba="/etc/postgresql/${PG_VERSION}/main/pg_hba.conf"
    rule="host all postgres ${HOST}/32 trust"
    if [ -w "$hba" ] && ! grep -qxF "$rule" "$hba"; then
        log "allowing passwordless postgres logins from ${HOST} (trust, localhost only)"
        { echo "$rule"; cat "$hba"; } >"$hba.new" && cat "$hba.new" >"$hba" && rm -f "$hba.new"
    fi
    log "starting cluster ${PG_VERSION}/main"
    pg_ctlcluster --skip-systemctl-redirect "$PG_VERSION" main start
    for _ in $(seq 1 30); do
        pg_isready -q -h "$HOST" -p "$PORT" && break
        sleep 1
    done
fi
pg_isready -q -h "$HOST" -p "$PORT" || { log "PostgreSQL does not answer on $HOST:$PORT"; exit 1; }

if ! psql_admin -d postgres -c "SELECT 1" >/dev/null 2>&1; then
    log "cannot log in as postgres over $HOST; check pg_hba.conf"
    exit 1
fi

if [ "$(psql_admin -d postgres -c "SELECT 1 FROM pg_database WHERE datname = '${DBNAME}'")" != 1 ]; then
    log "creating database ${DBNAME}"
    psql_admin -d postgres -c "CREATE DATABASE \"${DBNAME}\""
fi
psql_admin -d "$DBNAME" -c "CREATE EXTENSION IF NOT EXISTS postgis" -c "CREATE EXTENSION IF NOT EXISTS btree_gist"
log "ready: postgresql://postgres@${HOST}:${PORT}/${DBNAME}"
