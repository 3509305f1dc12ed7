#!/bin/sh
# Runs a command beside a throwaway PostgreSQL server on loopback, whose URL it exports as
# OHRC_TEST_POSTGRES_URL: the job queue tests then run against PostgreSQL as well as SQLite.
# Installs Debian's postgresql where missing (as root; otherwise the tests use SQLite only).
# Usage: sh scripts/postgres-test.sh COMMAND [ARG...]
set -eu
if [ -n "${OHRC_TEST_POSTGRES_URL:-}" ]; then
    exec "$@"
fi
pg_bin() { ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1; }
if [ -z "$(pg_bin)" ]; then
    if [ "$(id -u)" -ne 0 ]; then
        echo "PostgreSQL is not installed (sudo apt-get install postgresql): the queue tests" \
             "run on SQLite only" >&2
        exec "$@"
    fi
    echo "installing Debian packages: postgresql" >&2
    apt-get update -q >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends postgresql \
        >/dev/null
fi
BIN=$(pg_bin)
DIR=$(mktemp -d "${TMPDIR:-/tmp}/ohrc-postgres.XXXXXX")
AS=""
if [ "$(id -u)" -eq 0 ]; then  # initdb refuses to run as root
    chown postgres "$DIR"
    AS="runuser -u postgres --"
fi
as_owner() { (cd "$DIR" && $AS "$@"); }  # from a folder the server's user may enter
PORT=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0))
print(s.getsockname()[1])')
as_owner "$BIN/initdb" -D "$DIR/data" -U ohrc --auth=trust -E UTF8 >"$DIR/initdb.log"
OPTIONS="-c listen_addresses=127.0.0.1 -p $PORT -k $DIR -c max_connections=200"
OPTIONS="$OPTIONS -c fsync=off -c synchronous_commit=off"  # a throwaway server: speed first
as_owner "$BIN/pg_ctl" -D "$DIR/data" -l "$DIR/server.log" -w -o "$OPTIONS" start >/dev/null
cleanup() {
    as_owner "$BIN/pg_ctl" -D "$DIR/data" -m immediate -w stop >/dev/null 2>&1 || true
    rm -rf "$DIR"
}
trap cleanup EXIT
trap 'exit 130' INT TERM
export OHRC_TEST_POSTGRES_URL="postgresql+psycopg://ohrc@127.0.0.1:$PORT/postgres"
echo "PostgreSQL for the tests at $OHRC_TEST_POSTGRES_URL" >&2
"$@"
