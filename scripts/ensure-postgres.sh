#!/usr/bin/env bash
# Installs Debian's postgresql (initdb, pg_ctl, postgres) for the PostgreSQL store tests when
# missing. The tests start their own throw-away cluster; they skip with a reason when this could
# not install it.
set -u
if ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; then exit 0; fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  for attempt in 1 2 3 4 5 6; do
    # another apt run (e.g. ensure-chromium.sh) may hold the dpkg lock: wait and retry
    if DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql >/dev/null 2>&1; then
      # the tests start their own cluster: the package's default one need not run
      exit 0
    fi
    if [ "$attempt" = 1 ]; then apt-get update -qq >/dev/null 2>&1 || true; fi
    sleep 5
  done
  echo "ensure-postgres: could not install postgresql; PostgreSQL store tests will skip" >&2
else
  echo "ensure-postgres: initdb not found and not root; PostgreSQL store tests will skip" >&2
fi
exit 0
