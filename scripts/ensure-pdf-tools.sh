#!/usr/bin/env bash
# Installs poppler-utils (pdftoppm, pdftotext) for the report/board PDF tests when missing.
# Tests that need them skip with a reason when this could not install them.
set -u
if command -v pdftoppm >/dev/null 2>&1 && command -v pdftotext >/dev/null 2>&1; then exit 0; fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  for attempt in 1 2 3 4 5 6; do
    # another apt run (e.g. ensure-chromium.sh) may hold the dpkg lock: wait and retry
    if DEBIAN_FRONTEND=noninteractive apt-get install -y -qq poppler-utils >/dev/null 2>&1; then
      exit 0
    fi
    if [ "$attempt" = 1 ]; then apt-get update -qq >/dev/null 2>&1 || true; fi
    sleep 5
  done
  echo "ensure-pdf-tools: could not install poppler-utils; PDF page tests will skip" >&2
else
  echo "ensure-pdf-tools: pdftoppm not found and not root; PDF page tests will skip" >&2
fi
exit 0
