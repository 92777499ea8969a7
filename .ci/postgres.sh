#!/usr/bin/env bash
# A throwaway PostgreSQL 15 cluster on loopback for the tests of distributed tuning
# (tests/test_tune.py). Sourced by .ci/run: `pg_start` initialises a cluster in a temporary folder,
# starts it on 127.0.0.1 at a free port and exports SWARM_HRL_TEST_POSTGRES_DSN; `pg_stop` stops
# it and removes the folder. Installs Debian's postgresql-15 where it is missing. PostgreSQL refuses
# to run as root: under root the cluster belongs to the `postgres` system user the package creates.

PG_BIN=/usr/lib/postgresql/15/bin

pg_install() {
    if [ ! -x "$PG_BIN/initdb" ]; then
        echo "postgres: installing postgresql-15 from Debian's packages"
        if [ "$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq postgresql-15 >/dev/null
        else sudo apt-get update -qq && sudo apt-get install -y -qq postgresql-15 >/dev/null; fi
    fi
}

pg_as_owner() {   # run a command as the cluster's owner
    if [ "$(id -u)" = 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi
}

pg_start() {
    pg_install
    PG_DIR=$(mktemp -d /tmp/swarm-hrl-pg.XXXXXX)
    [ "$(id -u)" = 0 ] && chown postgres: "$PG_DIR"
    PG_PORT=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
    pg_as_owner "$PG_BIN/initdb" -D "$PG_DIR/data" -U swarm --auth=trust -E UTF8 >"$PG_DIR/initdb.log" 2>&1 \
        || { cat "$PG_DIR/initdb.log"; return 1; }
    pg_as_owner "$PG_BIN/pg_ctl" -D "$PG_DIR/data" -l "$PG_DIR/server.log" -w -t 60 \
        -o "-c listen_addresses=127.0.0.1 -p $PG_PORT -k $PG_DIR -c max_connections=50 -c fsync=off" start >/dev/null \
        || { cat "$PG_DIR/server.log"; return 1; }
    pg_as_owner "$PG_BIN/createdb" -h 127.0.0.1 -p "$PG_PORT" -U swarm optuna
    export SWARM_HRL_TEST_POSTGRES_DSN="postgresql://swarm@127.0.0.1:$PG_PORT/optuna"
    echo "postgres: PostgreSQL 15 on 127.0.0.1:$PG_PORT ($SWARM_HRL_TEST_POSTGRES_DSN)"
}

pg_stop() {
    if [ -n "${PG_DIR:-}" ] && [ -d "$PG_DIR/data" ]; then
        pg_as_owner "$PG_BIN/pg_ctl" -D "$PG_DIR/data" -m fast -w stop >/dev/null 2>&1 || true
        rm -rf "$PG_DIR"
    fi
}
