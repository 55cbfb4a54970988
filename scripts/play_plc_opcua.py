#!/usr/bin/env python3
"""Play the PLC over OPC UA: a whole calibration on a simulated rig, methods calls only.

    gantrycal serve --source sim --opcua opc.tcp://127.0.0.1:4840 &
    python scripts/play_plc_opcua.py [--url opc.tcp://127.0.0.1:4840] [--plan recommended]
        [--token T --cert-dir DIR]   # a server with a token: Basic256Sha256 + username

StartSession, RecordTouch A–D from the robot, NextMove → PushTcp (→ captured on arrival, or
Capture) until done, Solve, the verification touches and stations, Verify, Accept — the
sequence of docs/plc.md. The corner touches and the board move only happen by themselves on
the simulator. tests/backend/test_opcua.py drives the server with the same ``Plc`` and
``drive_moves``.
"""

from __future__ import annotations

import argparse
import asyncio
import socket
import sys
from pathlib import Path

from asyncua import Client, ua

NS_URI = "urn:gantrycal"
CLIENT_URI = "urn:gantrycal:play-plc"
NO_BASE = ua.Variant([], ua.VariantType.Double)


class Plc:
    """Calls by method name and answers by the declared output names (as a PLC's client
    interface does); variables by their string node ids."""

    def __init__(self, client: Client, ns: int) -> None:
        self.client, self.ns = client, ns
        self._outputs: dict[str, list[str]] = {}

    def node(self, name: str):
        return self.client.get_node(ua.NodeId(name, self.ns))

    async def read(self, name: str):
        return await self.node(name).read_value()

    async def call(self, method: str, *args) -> dict:
        """The outputs as a dict (``Status`` as an int); refusals are answers, not raised."""
        node = self.node(f"Gantrycal.{method}")
        if method not in self._outputs:
            out = await (await node.get_child("0:OutputArguments")).read_value()
            self._outputs[method] = [a.Name for a in out]
        variants = [a if isinstance(a, ua.Variant) else
                    ua.Variant(a, ua.VariantType.Double) if isinstance(a, list) else
                    ua.Variant(a) for a in args]
        req = ua.CallMethodRequest(ObjectId=self.node("Gantrycal").nodeid,
                                   MethodId=node.nodeid, InputArguments=variants)
        res = (await self.client.uaclient.call([req]))[0]
        res.StatusCode.check()  # Bad only when the call itself failed (access, unknown method)
        out = dict(zip(self._outputs[method], [v.Value for v in res.OutputArguments],
                       strict=True))
        out["Status"] = out["Status"].value
        return out

    async def ok(self, method: str, *args) -> dict:
        out = await self.call(method, *args)
        if out["Status"] != 0 or out["Code"] != "ok":
            raise RuntimeError(f"{method}: {out['HttpStatus']} {out['Code']}: {out['Message']}"
                               f" — {out['Hint']}")
        return out


async def wait_for(predicate, timeout_s: float, what: str):
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while loop.time() < end:
        if v := await predicate():
            return v
        await asyncio.sleep(0.05)
    raise TimeoutError(f"timed out waiting for {what}")


async def stations_taken(plc: Plc) -> int:
    return (await plc.read("Session.StationsDone")
            + await plc.read("Session.VerificationStations"))


async def drive_moves(plc: Plc, timeout_s: float = 30.0, log=None) -> list[tuple[str, bool]]:
    """NextMove → PushTcp → (captured on arrival | Capture) until the plan is done; returns
    (station, captured by the server on arrival) in order."""
    taken = []
    for _ in range(64):
        m = await plc.ok("NextMove")
        if m["Done"]:
            return taken
        if m["HasTarget"]:
            await plc.ok("PushTcp", "", m["X"], m["Y"], m["Z"])
        if m["AutoCapture"]:
            before = await stations_taken(plc)

            async def captured(before=before):
                return await stations_taken(plc) > before or bool(
                    await plc.read("Service.LastErrorCode"))
            await wait_for(captured, timeout_s, f"the capture of {m['Station']}")
            if err := await plc.read("Service.LastErrorCode"):
                raise RuntimeError(f"{m['Station']}: {err}: "
                                   f"{await plc.read('Service.LastErrorMessage')}")
        else:
            await plc.ok("Capture", m["Station"])
        taken.append((m["Station"], m["AutoCapture"]))
        if log:
            log(f"  {m['Station']:7s} {m['Index']:2d}/{m['Total']} at "
                f"[{m['X']:.1f}, {m['Y']:.1f}, {m['Z']:.1f}]"
                + ("  (captured on arrival)" if m["AutoCapture"] else ""))
    raise RuntimeError(f"the plan did not finish: {taken}")


async def connect(url: str, *, token: str | None = None, cert_dir: Path | None = None,
                  timeout_s: float = 60.0) -> tuple[Client, Plc]:
    """An anonymous client, or with a token username/password over Basic256Sha256."""
    # a method call holds the connection while it runs (Solve ≈ 2 s): no 1 s watchdog
    client = Client(url, timeout=timeout_s, watchdog_intervall=timeout_s)
    if token:
        from asyncua.crypto.cert_gen import setup_self_signed_certificate
        from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256
        from cryptography.x509.oid import ExtendedKeyUsageOID

        folder = cert_dir or Path(".")
        folder.mkdir(parents=True, exist_ok=True)
        cert, key = folder / "plc_cert.der", folder / "plc_key.pem"
        await setup_self_signed_certificate(key, cert, CLIENT_URI, socket.gethostname(),
                                            [ExtendedKeyUsageOID.CLIENT_AUTH], {})
        client.application_uri = CLIENT_URI
        await client.set_security(SecurityPolicyBasic256Sha256, str(cert), str(key),
                                  mode=ua.MessageSecurityMode.SignAndEncrypt)
        client.set_user("plc")
        client.set_password(token)
    await client.connect()
    return client, Plc(client, await client.get_namespace_index(NS_URI))


async def play(url: str, plan: str, token: str | None, cert_dir: Path | None) -> int:
    client, plc = await connect(url, token=token, cert_dir=cert_dir)
    try:
        s = await plc.ok("StartSession", "", "", "play-plc", 0.0, plan)
        print(f"session {s['SessionId']}")
        for k in "ABCD":
            await plc.ok("RecordTouch", k, True, NO_BASE)
        print("touched A–D; the calibration stations:")
        await drive_moves(plc, log=print)
        cam2tool = (await plc.ok("Solve"))["Cam2Tool"]
        print("solved: cam2tool =")
        for i in (0, 4, 8, 12):
            print("  " + "  ".join(f"{v:10.4f}" for v in cam2tool[i:i + 4]))
        for k in "ABCD":  # the first verification touch moves the simulated board
            await plc.ok("RecordTouch", k, True, NO_BASE)
        print("verification touches done; the verification stations:")
        await drive_moves(plc, log=print)
        v = await plc.ok("Verify")
        print(f"verified: mean {v['MeanMm']:.3f} mm, worst {v['MaxMm']:.3f} mm, "
              f"{'PASS' if v['Passed'] else 'FAIL'}")
        if not v["Passed"]:
            return 1
        a = await plc.ok("Accept", "play-plc")
        print(f"accepted: calibration {a['CalibrationId']} is active")
        return 0
    finally:
        await client.disconnect()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default="opc.tcp://127.0.0.1:4840")
    ap.add_argument("--plan", choices=["recommended", "paper"], default="recommended")
    ap.add_argument("--token", default=None, help="the server's --token (username/password)")
    ap.add_argument("--cert-dir", type=Path, default=None,
                    help="where this client's certificate is kept (with --token)")
    a = ap.parse_args(argv)
    try:
        return asyncio.run(play(a.url, a.plan, a.token, a.cert_dir))
    except (RuntimeError, TimeoutError, ua.UaError, OSError) as e:
        print(f"play_plc_opcua: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
