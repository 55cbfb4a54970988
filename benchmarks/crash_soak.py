"""Crash safety: the full calibration flow against a real ``gantrycal serve`` that is SIGKILLed
at random moments; after each restart every acknowledged write must be there, and the flow
then finishes.

Each round starts the server on the same data folder, replays the flow from the first step
not yet acknowledged, and kills the server (process group: the analysis worker too) after a
seeded random delay. A step is *acknowledged* when its 2xx answer reached the client. After
every restart the checker reads back every acknowledged write: touch bases, station TCPs
and sizes, the solve result, the verification result, the accepted calibration (by id), and
that each session's revision did not go back. A step whose answer was lost to the kill may
or may not have been applied (both are correct); it is redone, and a 409 for a
solve/verify/accept that the restarted server already shows done counts as done.

Usage: ``python benchmarks/crash_soak.py [--kills 50] [--seed 1] [--max-delay 5]``
Prints one line per round and a summary; exits 1 on the first lost write.
"""

from __future__ import annotations

import argparse
import http.client
import json
import random
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks._live import API, Server, multipart, request  # noqa: E402
from calib_core.formats import bundle_to_zip_bytes, write_npy  # noqa: E402
from calib_core.formats.images import encode_png  # noqa: E402
from calib_core.simulate import simulate_session  # noqa: E402


def flow_steps(session) -> list[tuple]:
    """The wizard's flow as (kind, arg) steps; files encoded once."""
    steps: list[tuple] = [("create", None)]
    steps += [("touch", ("calibration", t.corner, t.base.tolist())) for t in session.touches]
    for s in session.stations:
        steps.append(("station", ("calibration", s.name, s.tcp.tolist(),
                                  multipart({"tcp": json.dumps(s.tcp.tolist())},
                                            {"image": (f"{s.name}.png", encode_png(s.image)),
                                             "cloud": (f"{s.name}.npy", write_npy(s.cloud))}))))
    steps.append(("solve", None))
    steps += [("touch", ("verification", t.corner, t.base.tolist()))
              for t in session.verification_touches]
    for s in session.verification_stations:
        steps.append(("station", ("verification", s.name, s.tcp.tolist(),
                                  multipart({"tcp": json.dumps(s.tcp.tolist())},
                                            {"image": (f"{s.name}.png", encode_png(s.image)),
                                             "cloud": (f"{s.name}.npy", write_npy(s.cloud))}))))
    steps += [("verify", None), ("accept", None)]
    steps.append(("import", bundle_to_zip_bytes(session)))  # the same session as a bundle
    return steps


class Ledger:
    """What the client saw acknowledged, per session."""

    def __init__(self) -> None:
        self.sessions: dict[str, dict] = {}

    def check(self, conn, data_dir: str | None = None) -> list[str]:
        problems = []
        status, data = request(conn, "GET", f"{API}/sessions")
        cut_off = [s["id"] for s in json.loads(data) if s.get("importing")] if status == 200 \
            else []
        if cut_off:  # a bundle import a kill cut off must not survive the restart
            problems.append(f"imports cut off by a kill left behind: {cut_off}")
        stage = Path(data_dir or "", "staging")
        if data_dir and stage.is_dir():  # named <server pid>-…: a dead one's must be gone
            pids = [p.name.split("-")[0] for p in stage.iterdir()]
            left = [p for p in pids if not (p.isdigit() and Path(f"/proc/{p}").exists())]
            if left:
                problems.append(f"staging folders of dead servers left: {left}")
        for sid, ack in self.sessions.items():
            status, data = request(conn, "GET", f"{API}/sessions/{sid}")
            if status != 200:
                problems.append(f"{sid}: GET answered {status} {data[:120]!r}")
                continue
            v = json.loads(data)
            if v["revision"] < ack["revision"]:
                problems.append(f"{sid}: revision {v['revision']} < acknowledged "
                                f"{ack['revision']}")
            for (phase, corner), base in ack["touches"].items():
                got = (v["touches"] if phase == "calibration"
                       else v["verification"]["touches"]).get(corner)
                if got is None or got["base"] != base:
                    problems.append(f"{sid}: {phase} touch {corner} lost ({got})")
            for (phase, name), (tcp, w) in ack["stations"].items():
                lst = v["stations"] if phase == "calibration" else v["verification"]["stations"]
                got = next((s for s in lst if s["name"] == name), None)
                if got is None or got["tcp"] != tcp or got["width"] != w:
                    problems.append(f"{sid}: {phase} station {name} lost")
            if ack.get("result") is not None and v["result"] != ack["result"]:
                problems.append(f"{sid}: solve result lost or changed")
            if ack.get("verification") is not None and v["verification"]["result"] != ack[
                    "verification"]:
                problems.append(f"{sid}: verification result lost or changed")
            for imported, result in ack.get("imports", {}).items():
                st, got = request(conn, "GET", f"{API}/sessions/{imported}")
                if st != 200 or json.loads(got)["result"] != result:
                    problems.append(f"{sid}: imported session {imported} lost ({st})")
            if ack.get("calibration_id") is not None:
                st, cal = request(conn, "GET", f"{API}/calibrations/{ack['calibration_id']}")
                if st != 200:
                    problems.append(f"{sid}: accepted calibration {ack['calibration_id']} lost")
        return problems


def run_step(conn, step, ack: dict, sid: str | None):
    """Do one step; returns (sid, done). Raises OSError when the server went away."""
    kind, arg = step
    if kind == "create":
        status, data = request(conn, "POST", f"{API}/sessions", {"robot_id": "gantry1",
                                                                 "camera_id": "cam1",
                                                                 "operator": "soak"})
        assert status == 201, data[:200]
        v = json.loads(data)
        ack.update(revision=v["revision"], touches={}, stations={})
        return v["id"], True
    prefix = f"{API}/sessions/{sid}"
    if kind == "touch":
        phase, corner, base = arg
        path = f"{prefix}/{'verification/' if phase == 'verification' else ''}touches/{corner}"
        status, data = request(conn, "PUT", path, {"base": base})
        assert status == 200, data[:300]
        v = json.loads(data)
        ack["touches"][(phase, corner)] = base
    elif kind == "station":
        phase, name, tcp, (body, ctype) = arg
        path = f"{prefix}/{'verification/' if phase == 'verification' else ''}stations/{name}"
        status, data = request(conn, "PUT", path, body, {"Content-Type": ctype})
        assert status == 200, data[:300]
        v = json.loads(data)
        got = next(s for s in (v["stations"] if phase == "calibration"
                               else v["verification"]["stations"]) if s["name"] == name)
        ack["stations"][(phase, name)] = (tcp, got["width"])
    elif kind == "import":
        status, data = request(conn, "POST", f"{API}/bundles?filename=soak.zip", arg,
                               {"Content-Type": "application/zip"})
        assert status == 201, data[:300]
        v = json.loads(data)
        assert not v.get("importing"), "an acknowledged import still marked importing"
        ack.setdefault("imports", {})[v["id"]] = v["result"]
    else:  # solve / verify / accept
        body = {"name": f"cell-{sid}"} if kind == "accept" else {}
        status, data = request(conn, "POST", f"{prefix}/{kind}", body)
        if status == 409:  # its answer was lost to a kill, but it went through
            st, cur = request(conn, "GET", prefix)
            v = json.loads(cur)
            done_states = {"solve": ("solved", "ready_to_verify", "verified", "accepted"),
                           "verify": ("verified", "accepted"), "accept": ("accepted",)}[kind]
            assert v["state"] in done_states, (kind, v["state"], data[:300])
        else:
            assert status == 200, (kind, data[:300])
            v = json.loads(data)
        if kind == "solve":
            ack["result"] = v["result"]
        elif kind == "verify":
            ack["verification"] = v["verification"]["result"]
        else:
            ack["calibration_id"] = v["calibration_id"]
    ack["revision"] = max(ack["revision"], v["revision"])
    return sid, True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kills", type=int, default=50)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--max-delay", type=float, default=5.0,
                    help="a kill comes uniform(0, max-delay) s after the server is up")
    ap.add_argument("--data-dir", help="default: a temporary folder")
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    session, _ = simulate_session(args.seed)
    steps = flow_steps(session)
    ledger = Ledger()
    tmp = tempfile.TemporaryDirectory()
    data_dir = args.data_dir or tmp.name
    server = Server(data_dir, "--source", "upload")
    kills = flows = checked = 0
    sid = None
    i = 0  # next step of the current flow
    t0 = time.time()
    try:
        while kills < args.kills:
            server.start()
            conn = server.conn(60)
            problems = ledger.check(conn, data_dir)
            checked += sum(len(a["touches"]) + len(a["stations"]) + 1
                           for a in ledger.sessions.values())
            if problems:
                print("LOST WRITES after restart:", *problems, sep="\n  ")
                return 1
            delay = rng.uniform(0, args.max_delay)
            timer = threading.Timer(delay, server.kill)
            timer.start()
            done_before = i
            try:
                while True:
                    if i == len(steps):
                        flows += 1
                        sid, i = None, 0
                    if sid is None and i == 0:
                        ack: dict = {}
                        new_sid, _ = run_step(conn, steps[0], ack, None)
                        sid = new_sid
                        ledger.sessions[sid] = ack
                        i = 1
                        continue
                    run_step(conn, steps[i], ledger.sessions[sid], sid)
                    i += 1
            # the kill: a refused/reset connection, or a response cut off mid-body
            # (an unread answer is not an acknowledgement)
            except (OSError, ConnectionError, http.client.HTTPException) as e:
                kind = type(e).__name__
            timer.join()
            kills += 1
            print(f"kill {kills:3d} after {delay:4.2f} s: steps {done_before}→{i} of "
                  f"{len(steps)} acknowledged, flows finished {flows} ({kind})", flush=True)
        # the last restart: check, then finish the flow
        server.start()
        conn = server.conn(60)
        problems = ledger.check(conn, data_dir)
        if problems:
            print("LOST WRITES after restart:", *problems, sep="\n  ")
            return 1
        while sid is not None and i < len(steps):
            run_step(conn, steps[i], ledger.sessions[sid], sid)
            i += 1
        flows += sid is not None
        problems = ledger.check(conn, data_dir)
        if problems:
            print("LOST WRITES at the end:", *problems, sep="\n  ")
            return 1
    finally:
        server.kill()
        tmp.cleanup()
    print(f"\n{kills} SIGKILLs (seed {args.seed}), {flows} full flows finished, "
          f"{len(ledger.sessions)} sessions, {checked} acknowledged writes re-read after "
          f"restarts: 0 lost; {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
