#!/usr/bin/env bash
# A throwaway PostgreSQL server on the loopback interface, for the tests of `airsled tune`.
#
#   eval "$(bash .ci/postgres.sh start)"   # installs Debian's postgresql if needed, starts the
#                                          # server, creates the database, prints
#                                          # `export AIRSLED_TEST_PG_URL=postgresql://...`
#                                          # (and AIRSLED_TEST_PG_STARTED=1 when this call
#                                          # started the server, so that its caller stops it)
#   bash .ci/postgres.sh stop
#
# .ci/run and developers use this same script. A start that fails after starting the server
# stops it again: it never leaves a server running behind an error. The server listens on 127.0.0.1 only, port
# $AIRSLED_PG_PORT (55432 by default), with its data in $AIRSLED_PG_DIR (a temporary folder by
# default) and trust authentication: it is for tests, never for data you want to keep.
set -euo pipefail
action=${1:-start}
port=${AIRSLED_PG_PORT:-55432}
dir=${AIRSLED_PG_DIR:-/tmp/airsled-pg-$port}
db=airsled_test
role=airsled

find_bin() {
  local d
  d=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1 || true)
  if [[ -z "$d" ]] && command -v initdb >/dev/null 2>&1; then d=$(dirname "$(command -v initdb)"); fi
  echo "$d"
}

bin=$(find_bin)
if [[ -z "$bin" && "$action" == start ]]; then
  if command -v apt-get >/dev/null 2>&1 && [[ $(id -u) -eq 0 ]]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null
    apt-get install -y -qq --no-install-recommends postgresql >/dev/null
    bin=$(find_bin)
  fi
fi
if [[ -z "$bin" ]]; then
  echo "postgres.sh: no PostgreSQL server binaries (install Debian's postgresql)" >&2
  exit 1
fi

# PostgreSQL refuses to run as root: as root, run it as the postgres user the package created.
as_owner() {
  if [[ $(id -u) -eq 0 ]]; then runuser -u postgres -- "$@"; else "$@"; fi
}

case "$action" in
  start)
    if [[ ! -f "$dir/PG_VERSION" ]]; then
      mkdir -p "$dir"
      [[ $(id -u) -eq 0 ]] && chown postgres: "$dir"
      as_owner "$bin/initdb" -D "$dir" -U "$role" -A trust --no-sync >"$dir.initdb.log" 2>&1 || {
        cat "$dir.initdb.log" >&2
        exit 1
      }
    fi
    started=
    if ! as_owner "$bin/pg_ctl" -D "$dir" status >/dev/null 2>&1; then
      # from here on, an error stops the server this call started
      trap 'as_owner "$bin/pg_ctl" -D "$dir" -w stop -m fast >/dev/null 2>&1 || true' EXIT
      as_owner "$bin/pg_ctl" -D "$dir" -w -t 60 -l "$dir/server.log" \
        -o "-c listen_addresses=127.0.0.1 -p $port -k $dir -c max_connections=200 -c fsync=off" \
        start >/dev/null || {
        cat "$dir/server.log" >&2
        exit 1
      }
      started=1
    fi
    if ! "$bin/psql" -h 127.0.0.1 -p "$port" -U "$role" -d postgres -tAc \
      "SELECT 1 FROM pg_database WHERE datname = '$db'" | grep -q 1; then
      "$bin/createdb" -h 127.0.0.1 -p "$port" -U "$role" "$db"
    fi
    trap - EXIT
    echo "export AIRSLED_TEST_PG_URL=postgresql://$role@127.0.0.1:$port/$db"
    if [[ -n "$started" ]]; then echo "export AIRSLED_TEST_PG_STARTED=1"; fi
    ;;
  stop)
    if [[ -f "$dir/PG_VERSION" ]]; then as_owner "$bin/pg_ctl" -D "$dir" -w stop -m fast >/dev/null; fi
    ;;
  *)
    echo "usage: $0 start|stop" >&2
    exit 2
    ;;
esac
