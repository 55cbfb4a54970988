"""How far the wizard's live camera view trails a fast PLC walk, and what it costs the server.

A real ``gantrycal serve --source sim`` (no viewer), the wizard open at its capture step in
Debian chromium (Playwright), and a PLC that walks ``--legs`` legs of ``--leg-mm`` mm at
``--push-hz`` pushes per second (``POST /robot/tcp``, ``--leg-s`` per leg), standing
``--still-s`` at each end. The walk keeps 7 mm above the plan's stations so nothing is captured
on arrival (only the preview is measured). The page records, by a MutationObserver on the
caption under the image, when each new TCP ("live at x, y, z") appeared.

Per leg: the arrival lag (last push → the caption names the arrival TCP); over the walk, the
frames shown (distinct TCPs in the caption) and the page's preview requests.
Server CPU: utime+stime of the server process over the walk (/proc), as a share of one core;
preview requests: the page's own count.

Usage: ``nice -n 19 .venv/bin/python benchmarks/preview_lag.py [--legs 6] [--leg-mm 36.6]
[--leg-s 0.5] [--push-hz 20] [--still-s 2.5]``
Target: arrival lag p50 and max within a few hundred ms (on an idle machine; a loaded one adds
its scheduling delay to the ~0.19 s render); server CPU while the PLC walks well under half a
core.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._live import API, Server, request  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]

# the caption's TCPs as they appear (Date.now() ms), from the wizard's own text
OBSERVE_JS = """() => {
  window.__seen = [];
  const note = () => {
    const p = S.preview;
    if (p && p.tcp) window.__seen.push([Date.now(), p.tcp.slice()]);
  };
  new MutationObserver(note).observe(document.querySelector('#panel'),
    {subtree: true, childList: true, characterData: true});
  performance.setResourceTimingBufferSize(100000);
  window.__previewRequests = () => performance.getEntriesByType('resource')
    .filter((e) => e.name.includes('/camera/preview.jpg')).length;
}"""


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pct(values, q):
    s = sorted(values)
    return s[min(len(s) - 1, int(round(q / 100 * (len(s) - 1))))] if s else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--legs", type=int, default=6)
    ap.add_argument("--leg-mm", type=float, default=36.6)
    ap.add_argument("--leg-s", type=float, default=0.5)
    ap.add_argument("--push-hz", type=float, default=20.0)
    ap.add_argument("--still-s", type=float, default=2.5)
    a = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp, Server(Path(tmp) / "data", "--source", "sim") as srv:
        conn = [srv.conn()]

        def call(method, path, body=None):
            try:
                st, raw = request(conn[0], method, API + path, body)
            except OSError:  # the keep-alive connection timed out while the page loaded
                conn[0] = srv.conn()
                st, raw = request(conn[0], method, API + path, body)
            assert st < 300, (st, raw[:300])
            return json.loads(raw)

        s = call("POST", "/sessions", {"operator": "bench", "plan": "recommended"})
        for corner in "ABCD":
            s = call("PUT", f"/sessions/{s['id']}/touches/{corner}", {"from_robot": True})
        start = call("GET", "/sim")["suggested_tcp"]
        start = [start[0], start[1], start[2] + 7.0]  # off the plan: no capture on arrival
        call("POST", "/robot/tcp", {"tcp": start})
        t_start = time.time()
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(f"http://127.0.0.1:{srv.port}/?session={s['id']}")
            page.wait_for_selector("body[data-ready='1']", timeout=60_000)
            page.wait_for_selector("#panel[data-step=capture]", timeout=60_000)
            page.wait_for_function("S.preview && S.preview.tcp && S.preview.tcp.length === 3",
                                   timeout=60_000)
            time.sleep(a.still_s)
            page.evaluate(OBSERVE_JS)
            req0 = page.evaluate("window.__previewRequests()")
            cpu0, t_walk0 = cpu_s(srv.proc.pid), time.monotonic()
            pushes: list[tuple[float, list[float]]] = [(t_start, list(start))]  # (time, tcp)
            arrivals: list[tuple[float, list[float]]] = []
            tcp = list(start)
            n_push = max(1, int(round(a.leg_s * a.push_hz)))
            for leg in range(a.legs):
                axis, sign = leg % 2, 1 if (leg // 2) % 2 == 0 else -1
                origin = list(tcp)
                for k in range(1, n_push + 1):
                    tcp = list(origin)
                    tcp[axis] += sign * a.leg_mm * k / n_push
                    call("POST", "/robot/tcp", {"tcp": tcp})
                    pushes.append((time.time(), list(tcp)))
                    time.sleep(1.0 / a.push_hz)
                arrivals.append(pushes[-1])
                time.sleep(a.still_s)
            walk_s = time.monotonic() - t_walk0
            cpu = cpu_s(srv.proc.pid) - cpu0
            seen = page.evaluate("window.__seen")
            requests = page.evaluate("window.__previewRequests()") - req0
            browser.close()

    def same(u, v):
        return max(abs(x - y) for x, y in zip(u, v, strict=True)) < 0.06  # caption: 0.1 mm

    lags = []
    for t_arr, tcp in arrivals:
        shown = [t / 1000 for t, v in seen if t / 1000 >= t_arr - 1e-3 and same(v, tcp)]
        lags.append((shown[0] - t_arr) if shown else float("inf"))
    moving_s = a.legs * a.leg_s
    print(f"preview lag behind a PLC walk: {a.legs} legs of {a.leg_mm:g} mm in {a.leg_s:g} s "
          f"({a.push_hz:g} pushes/s), {a.still_s:g} s still at each end")
    print(f"{'quantity':<44}{'p50':>10}{'max':>10}")
    print(f"{'arrival lag (last push → caption), ms':<44}{1000 * pct(lags, 50):>10.0f}"
          f"{1000 * max(lags):>10.0f}")
    print(f"server CPU over the walk: {cpu:.2f} s in {walk_s:.1f} s "
          f"({100 * cpu / walk_s:.0f} % of a core; moving {moving_s:.1f} s of it); "
          f"preview requests: {requests} ({requests / walk_s:.1f}/s), frames shown: "
          f"{len({tuple(v) for _, v in seen})}; load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
