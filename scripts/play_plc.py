#!/usr/bin/env python3
"""Play the PLC against a running server: walk a session's station plan through next_move.

    python scripts/play_plc.py SESSION_ID [--url http://127.0.0.1:8000] [--token T]

Asks ``GET /sessions/{id}/next_move``, pushes the target TCP (``POST /robot/tcp``) as a gantry
reporting arrival would, waits until the server has captured the station, and repeats until the
plan is done. On ``--source sim`` the pushed TCP moves the simulated gantry. Standard library only.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import urllib.error
import urllib.request


def call(url: str, token: str | None, body: dict | None = None) -> dict:
    req = urllib.request.Request(url, data=None if body is None else json.dumps(body).encode(),
                                 headers={"Content-Type": "application/json",
                                          **({"Authorization": f"Bearer {token}"} if token
                                             else {})})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return json.load(r)
    except urllib.error.HTTPError as e:
        err = json.load(e)
        sys.exit(f"{e.code} {err.get('code')}: {err.get('message')} — {err.get('hint', '')}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("session_id")
    ap.add_argument("--url", default="http://127.0.0.1:8000")
    ap.add_argument("--token", default=None)
    ap.add_argument("--timeout", type=float, default=30.0, help="seconds per station")
    a = ap.parse_args(argv)
    api = a.url.rstrip("/") + "/api/v1"
    nm = f"{api}/sessions/{a.session_id}/next_move"
    m = call(nm, a.token)
    while not m.get("done"):
        if m["tcp"] is None:
            sys.exit(f"{m['station']}: {m.get('hint')}")
        name = m["station"]
        print(f"{m['index']:>2}/{m['total']} {name:<7} → {[round(v, 1) for v in m['tcp']]}",
              flush=True)
        call(f"{api}/robot/tcp", a.token, {"tcp": m["tcp"], "robot_id": m["robot_id"]})
        t0 = time.monotonic()
        while True:
            time.sleep(0.2)
            m = call(nm, a.token)
            if m.get("done") or m["station"] != name:
                break
            if m.get("last_error"):
                e = m["last_error"]
                sys.exit(f"{name}: {e.get('code')}: {e.get('message')} — {e.get('hint', '')}")
            if time.monotonic() - t0 > a.timeout:
                sys.exit(f"{name}: not captured within {a.timeout:g} s (status {m['status']})")
    print(f"done: {m.get('captured', '?')}/{m.get('total', '?')} stations captured")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
