#!/usr/bin/env bash
# Starts a throwaway PostgreSQL for the tests on loopback and prints its URL (the value of
# GEARUQ_TEST_POSTGRES_URL). Idempotent: installs Debian's `postgresql` only when no server binaries exist,
# creates the cluster only once, and leaves a running server alone.
#
#   PGPORT (default 55432, clear of a system cluster on 5432)   port on 127.0.0.1
#   GEARUQ_PG_DIR (default /tmp/gearuq-pg-$PGPORT)   data directory (trust authentication on loopback only)
#
# PostgreSQL refuses to run as root, so as root the server runs as the `postgres` user the package creates.
set -euo pipefail
port="${PGPORT:-55432}"
dir="${GEARUQ_PG_DIR:-/tmp/gearuq-pg-$port}"

bin="$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1 || true)"
if [ -z "$bin" ] || [ ! -x "$bin/initdb" ]; then
  echo "installing postgresql (Debian)" >&2
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >&2
  apt-get install -y -qq --no-install-recommends postgresql >&2
  bin="$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -n 1)"
fi

as_owner() {
  if [ "$(id -u)" = 0 ]; then
    runuser -u postgres -- "$@"
  else
    "$@"
  fi
}

if [ ! -s "$dir/PG_VERSION" ]; then
  mkdir -p "$dir"
  [ "$(id -u)" = 0 ] && chown postgres: "$dir"
  as_owner "$bin/initdb" -D "$dir" -U postgres --auth=trust --encoding=UTF8 --no-sync >/dev/null
fi
if ! as_owner "$bin/pg_ctl" -D "$dir" status >/dev/null 2>&1; then
  # fsync off: a test server that loses its data in a crash of the machine loses nothing of value, and the
  # suites commit thousands of small transactions.
  as_owner "$bin/pg_ctl" -D "$dir" -l "$dir/server.log" -w \
    -o "-h 127.0.0.1 -p $port -k /tmp -c fsync=off -c synchronous_commit=off -c max_connections=300" start >&2
fi
echo "postgres://postgres@127.0.0.1:$port/postgres"
