#!/usr/bin/env bash
# Installs Debian's chromium for the browser tests when it is missing (never `playwright install`),
# and a CJK font (fonts-wqy-microhei, 1.6 MB) so the 简体中文 UI renders instead of boxes.
# Needs root and apt-get; otherwise it says what is missing and skips (the tests then skip, or run
# with whatever fonts exist).
set -u
need=()
command -v chromium >/dev/null 2>&1 || need+=(chromium)
if ! fc-list 2>/dev/null | grep -qi -e "wqy" -e "noto sans cjk" -e "noto serif cjk"; then
  dpkg -s fonts-wqy-microhei >/dev/null 2>&1 || need+=(fonts-wqy-microhei)
fi
[ ${#need[@]} -eq 0 ] && exit 0
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null) \
    || echo "ensure-chromium: could not install ${need[*]}; browser tests may skip" >&2
else
  echo "ensure-chromium: missing ${need[*]} and not root; install with: sudo apt-get install ${need[*]}" >&2
fi
exit 0
