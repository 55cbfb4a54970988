#!/usr/bin/env bash
# Installs Debian's chromium for the browser tests when it is missing (never `playwright install`).
set -u
if command -v chromium >/dev/null 2>&1; then exit 0; fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
    || echo "ensure-chromium: could not install chromium; browser tests will skip" >&2
else
  echo "ensure-chromium: chromium not found and not root; browser tests will skip" >&2
fi
exit 0
