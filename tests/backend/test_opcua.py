"""The OPC UA server (backend/opcua/) driven by an asyncua client, as a PLC would drive it.

Each test starts the app with ``opcua_url`` on a free port; the client runs in its own event
loop in the test thread while the server runs on the app's loop (TestClient's thread). REST
calls are made only to compare with, or to show that both interfaces share one session.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import shutil
import socket
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from asyncua import Client, ua
from asyncua.crypto.cert_gen import setup_self_signed_certificate
from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256
from cryptography.x509.oid import ExtendedKeyUsageOID

from backend.app import create_app
from backend.config import Settings
from backend.opcua import nodes
from backend.opcua.methods import METHODS
from backend.opcua.server import ensure_certificate
from calib_core.catalog import wizard_keys
from scripts import play_plc_opcua as play_plc
from scripts.play_plc_opcua import Plc, connect, drive_moves

from .conftest import API, rotation_error_deg

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

NS_URI = "urn:gantrycal"
TOKEN = "s3cret-token"
CLIENT_URI = "urn:gantrycal:test-plc"
DOCS = Path(__file__).resolve().parents[2] / "docs" / "plc.md"


def free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@contextmanager
def opcua_app(tmp_path, **overrides):
    url = f"opc.tcp://127.0.0.1:{free_port()}"
    settings = Settings(data_dir=tmp_path / "data", viewer=False, opcua_url=url,
                        analysis_timeout_s=None, plc_settle_s=0.1, **overrides)
    with TestClient(create_app(settings)) as c:
        yield c, url


class Changes:
    """Data-change handler: every value seen per node name."""

    def __init__(self, names: dict) -> None:
        self.names = names
        self.seen: dict[str, list] = {n: [] for n in names.values()}
        self.event = asyncio.Event()

    def datachange_notification(self, node, val, data):
        self.seen[self.names[node.nodeid]].append(val)
        self.event.set()

    def status_change_notification(self, status):
        pass


async def wait_for(predicate, timeout_s: float = 10.0, what: str = ""):
    return await play_plc.wait_for(predicate, timeout_s, what)


def test_whole_simulated_flow_over_opcua_only(tmp_path, caplog):
    caplog.set_level(logging.WARNING)
    with opcua_app(tmp_path) as (c, url):
        async def flow():
            client, plc = await connect(url)
            try:
                names = {plc.node(n).nodeid: n for n in
                         ("Service.ChangeCount", "Session.State", "Service.NextActionCode",
                          "Service.Busy")}
                changes = Changes(names)
                sub = await client.create_subscription(50, changes)
                await sub.subscribe_data_change(list(map(client.get_node, names)),
                                               queuesize=256)  # every change, none merged
                assert await plc.read("Service.State") == "idle"
                s = await plc.ok("StartSession", "gantry1", "cam1", "ada", 0.0, "recommended")
                sid = s["SessionId"]
                assert await wait_for(lambda: _eq(plc, "Session.Id", sid), what="Session.Id")
                for k in "ABCD":
                    assert await plc.read("Session.Corner") in (k, "")
                    out = await plc.ok("RecordTouch", k, True,
                                       ua.Variant([], ua.VariantType.Double))
                    assert json.loads(out["Detail"])["warnings"] == []
                await wait_for(lambda: _eq(plc, "Session.State", "capturing"), what="capturing")
                stations = await drive_moves(plc)  # the PLC-driven plan: capture on arrival
                assert len(stations) == 14 and [n for n, _ in stations[:3]] == [
                    "P0", "PX", "PY"] and all(auto for _, auto in stations), stations
                solved = await plc.ok("Solve")
                truth = c.get(f"{API}/sim/truth").json()
                true = np.array(truth["cam2tool"])
                got = np.array(solved["Cam2Tool"]).reshape(4, 4)
                assert rotation_error_deg(got[:3, :3], true[:3, :3]) < 0.05
                assert np.linalg.norm(got[:3, 3] - true[:3, 3]) < 0.3
                for k in "ABCD":  # the first verification touch moves the simulated board
                    await plc.ok("RecordTouch", k, True, ua.Variant([], ua.VariantType.Double))
                assert c.get(f"{API}/sim").json()["board_moves"] == 1
                v_stations = await drive_moves(plc)  # the PLC calls Capture
                assert v_stations == [(f"V{i}", False) for i in range(1, 5)]
                v = await plc.ok("Verify")
                assert v["Passed"] and v["MaxMm"] < 0.2, v
                a = await plc.ok("Accept", "ada")
                await wait_for(lambda: _eq(plc, "Session.State", "accepted"), what="accepted")

                # the active calibration, read back, equals the REST answer
                pre = nodes.pair_prefix("gantry1", "cam1")
                active = c.get(f"{API}/calibrations/active",
                               params={"robot_id": "gantry1", "camera_id": "cam1"}).json()
                await wait_for(lambda: _eq(plc, f"{pre}.Id", a["CalibrationId"]),
                               what="the calibration's nodes")
                assert active["id"] == a["CalibrationId"] and active["session_id"] == sid
                m = np.array(active["cam2tool"])
                assert np.allclose(await plc.read(f"{pre}.Cam2Tool"), m.reshape(-1), atol=1e-12)
                assert np.allclose(await plc.read(f"{pre}.CameraToCommanded"),
                                   np.reshape(active["result"]["camera_to_commanded"], -1))
                assert np.allclose(await plc.read(f"{pre}.R"), m[:3, :3].reshape(-1))
                assert np.allclose(await plc.read(f"{pre}.T"), m[:3, 3])
                q = np.array(await plc.read(f"{pre}.Quaternion"))
                assert np.allclose(q, active["result"]["quaternion_wxyz"], atol=1e-9)
                assert np.allclose(await plc.read(f"{pre}.EulerZYXIntrinsic"),
                                   active["result"]["euler_deg"]["angles"], atol=1e-9)
                assert await plc.read(f"{pre}.Verdict") == "PASS"
                assert await plc.read(f"{pre}.VerificationMaxMm") == pytest.approx(
                    active["verification"]["max_mm"])
                assert await plc.read(f"{pre}.AcceptedBy") == "ada"

                # Transform over OPC UA == POST /transform
                rng = np.random.default_rng(3)
                pts = rng.uniform(-50, 50, (5, 3)) + [0, 0, 300]
                tcp = [312.5, 190.0, 101.0]
                t = await plc.ok("Transform", pts.reshape(-1).tolist(), tcp, "gantry1", "cam1")
                rest = c.post(f"{API}/transform", json={
                    "points": pts.tolist(), "tcp": tcp, "robot_id": "gantry1",
                    "camera_id": "cam1"}).json()
                assert np.allclose(np.reshape(t["Points"], (-1, 3)), rest["points_base"],
                                   rtol=0, atol=1e-9)
                assert t["CalibrationId"] == rest["calibration_id"]

                # the PLC's cue: data changes arrived for every state on the way
                await asyncio.sleep(0.2)
                states = changes.seen["Session.State"]
                for st in ("touching", "capturing", "ready_to_solve", "solved",
                           "ready_to_verify", "verified", "accepted"):
                    assert st in states, states
                assert changes.seen["Service.ChangeCount"][-1] > 20
                assert True in changes.seen["Service.Busy"]  # while capturing or solving
                assert await plc.read("Service.Busy") is False
                await sub.delete()
            finally:
                await client.disconnect()

        asyncio.run(flow())
        # the same session, seen over REST: every station saw the whole board
        j = c.get(f"{API}/sessions/{c.get(f'{API}/sessions').json()[0]['id']}").json()
        assert j["state"] == "accepted"
        assert [s["circles_found"] for s in j["stations"] + j["verification"]["stations"]] == \
            [44] * 18
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert errors == [], errors


class Events:
    def __init__(self) -> None:
        self.messages: list[str] = []

    def event_notification(self, event):
        self.messages.append(event.Message.Text)


async def _true(value) -> bool:
    return bool(value)


async def _eq(plc: Plc, name: str, value) -> bool:
    return await plc.read(name) == value


def test_one_session_for_both_interfaces(tmp_path):
    """Begun in the browser (REST), continued over OPC UA, finished over REST."""
    with opcua_app(tmp_path) as (c, url):
        sid = c.post(f"{API}/sessions", json={"operator": "bo"}).json()["id"]
        for k in "AB":
            assert c.put(f"{API}/sessions/{sid}/touches/{k}",
                         json={"from_robot": True}).status_code == 200

        async def plc_part():
            client, plc = await connect(url)
            try:
                await wait_for(lambda: _eq(plc, "Session.Corner", "C"), what="corner C")
                assert await plc.read("Session.Id") == sid
                events = Events()
                sub = await client.create_subscription(50, events)
                await sub.subscribe_events(plc.node("Gantrycal"))
                for k in "CD":
                    await plc.ok("RecordTouch", k, True, ua.Variant([], ua.VariantType.Double))
                await wait_for(lambda: _true(any("capture P0" in m for m in events.messages)),
                               what="an event with the next action")
                await wait_for(lambda: _eq(plc, "Session.Station", "P0"), what="station P0")
                assert await plc.read("Service.NextActionCode") == "capture_station"
            finally:
                await client.disconnect()

        asyncio.run(plc_part())
        j = c.get(f"{API}/sessions/{sid}").json()
        assert j["state"] == "capturing" and sorted(j["touches"]) == list("ABCD")
        assert c.put(f"{API}/sessions/{sid}/stations/P0",
                     json={"capture": True}).status_code == 200


def test_bad_input_answers_the_documented_code(tmp_path):
    with opcua_app(tmp_path) as (c, url):
        async def calls():
            client, plc = await connect(url)
            try:
                out = await plc.call("Solve")
                assert out["Code"] == "no_active_session" and out["HttpStatus"] == 404
                assert out["Status"] == ua.StatusCodes.BadNotFound
                out = await plc.call("StartSession", "", "", "", 0.0, "")  # no operator
                assert (out["HttpStatus"], out["Code"]) == (422, "invalid_input")
                assert json.loads(out["Detail"])["field"] == "operator"
                await plc.ok("StartSession", "", "", "bo", 0.0, "")
                out = await plc.call("RecordTouch", "E", True,
                                     ua.Variant([], ua.VariantType.Double))
                assert (out["Status"], out["HttpStatus"], out["Code"]) == (
                    ua.StatusCodes.BadInvalidArgument, 422, "invalid_input")
                assert out["Message"] == "unknown corner 'E'"
                assert json.loads(out["Detail"])["message_code"] == "err_unknown_corner"
                out = await plc.call("Solve")
                assert (out["Status"], out["HttpStatus"], out["Code"]) == (
                    ua.StatusCodes.BadInvalidState, 409, "invalid_transition")
                assert json.loads(out["Detail"])["state"] == "touching"
                out = await plc.call("PushTcp", "", "x", 1.0, 2.0)
                assert (out["HttpStatus"], out["Code"]) == (422, "invalid_request")
                assert "X must be a Double" in out["Message"]
                out = await plc.call("PushTcp", "", 1.0)
                assert out["Code"] == "invalid_request" and "takes 4 arguments" in out["Message"]
                out = await plc.call("StartSession", "r" * 65, "", "", 0.0, "")
                assert out["Code"] == "invalid_request" and "robot_id" in out["Message"]
                out = await plc.call("StartSession", "", "", "", -1.0, "")
                assert (out["HttpStatus"], out["Code"]) == (422, "invalid_input")
                out = await plc.call("Transform", [1.0, 2.0, 3.0, 4.0],
                                     ua.Variant([], ua.VariantType.Double), "", "")
                assert out["Code"] == "invalid_input" and "triples" in out["Message"]
                out = await plc.call("Transform", [1.0, 2.0, 3.0],
                                     ua.Variant([], ua.VariantType.Double), "", "")
                assert (out["HttpStatus"], out["Code"]) == (404, "no_active_calibration")
                rest = c.post(f"{API}/transform", json={"points": [[1, 2, 3]]}).json()
                assert out["Message"] == rest["message"]
                await wait_for(lambda: _eq(plc, "Service.LastErrorCode",
                                           "no_active_calibration"), what="LastErrorCode")
            finally:
                await client.disconnect()

        asyncio.run(calls())


async def _client_cert(folder: Path) -> tuple[Path, Path]:
    cert, key = folder / "plc_cert.der", folder / "plc_key.pem"
    await setup_self_signed_certificate(key, cert, CLIENT_URI, "plc",
                                        [ExtendedKeyUsageOID.CLIENT_AUTH], {})
    return cert, key


async def _secure(url: str, cert: Path, key: Path, username=None, password=None) -> Client:
    client = Client(url, timeout=60, watchdog_intervall=60)
    client.application_uri = CLIENT_URI
    await client.set_security(SecurityPolicyBasic256Sha256, str(cert), str(key),
                              mode=ua.MessageSecurityMode.SignAndEncrypt)
    if username is not None:
        client.set_user(username)
        client.set_password(password)
    await client.connect()
    return client


def test_token_security_and_certificates(tmp_path):
    with opcua_app(tmp_path, token=TOKEN) as (c, url):
        async def checks():
            cert, key = await _client_cert(tmp_path)
            # what is offered: anonymous only unencrypted; username only encrypted
            probe = Client(url, timeout=60, watchdog_intervall=60)
            eps = await probe.connect_and_get_server_endpoints()
            offered = {(e.SecurityMode, e.SecurityPolicyUri.rsplit("#", 1)[-1]):
                       {t.TokenType for t in e.UserIdentityTokens} for e in eps}
            assert offered == {
                (ua.MessageSecurityMode.None_, "None"): {ua.UserTokenType.Anonymous},
                (ua.MessageSecurityMode.SignAndEncrypt, "Basic256Sha256"): {
                    ua.UserTokenType.Anonymous, ua.UserTokenType.UserName}}

            # anonymous: reads, no methods
            client, plc = await connect(url)
            try:
                assert await plc.read("Service.AuthRequired") is True
                req = ua.CallMethodRequest(ObjectId=plc.node("Gantrycal").nodeid,
                                           MethodId=plc.node("Gantrycal.Solve").nodeid)
                with pytest.raises(ua.uaerrors.BadUserAccessDenied):
                    await client.uaclient.call([req])
            finally:
                await client.disconnect()
            # wrong password: refused at login; the right one over an unencrypted channel too
            with pytest.raises(ua.uaerrors.BadUserAccessDenied):
                await _secure(url, cert, key, "plc", "wrong")
            plain = Client(url, timeout=60, watchdog_intervall=60)
            plain.set_user("plc")
            plain.set_password(TOKEN)
            with pytest.raises(ua.uaerrors.BadUserAccessDenied):
                await plain.connect()
            # username + token over Basic256Sha256 SignAndEncrypt: the whole paper-plan
            # calibration, as scripts/play_plc_opcua.py plays it
            assert await play_plc.play(url, "paper", TOKEN, tmp_path / "plc") == 0
            newest = c.get(f"{API}/sessions").json()[0]
            assert newest["state"] == "accepted" and newest["operator"] == "play-plc"
            assert len(c.get(f"{API}/sessions/{newest['id']}").json()["stations"]) == 3
            # a trust list (any certificate in trusted/): other clients refused, kept aside
            folder = tmp_path / "data" / "opcua"
            shutil.copy(folder / "server_cert.der", folder / "trusted" / "other.der")
            with pytest.raises(ua.uaerrors.BadCertificateUntrusted):
                await _secure(url, cert, key, "plc", TOKEN)
            rejected = list((folder / "rejected").glob("*.der"))
            assert [p.read_bytes() for p in rejected] == [cert.read_bytes()]
            shutil.move(rejected[0], folder / "trusted" / "plc.der")  # the admin trusts it
            client = await _secure(url, cert, key, "plc", TOKEN)  # no restart needed
            await client.disconnect()

        asyncio.run(checks())
    folder = tmp_path / "data" / "opcua"
    first = (folder / "server_cert.der").read_bytes()
    assert (folder / "server_key.pem").stat().st_mode & 0o077 == 0
    asyncio.run(ensure_certificate(folder, socket.gethostname()))  # what the next start does
    assert (folder / "server_cert.der").read_bytes() == first  # kept, not re-made


def test_docs_list_every_node_and_method():
    text = DOCS.read_text(encoding="utf-8")
    for spec in nodes.SERVICE_VARS:
        assert f"`{spec.name}`" in text, spec.name
    for spec in nodes.CALIBRATION_VARS:
        assert f"`.{spec.name}`" in text, spec.name
    for m in METHODS:
        assert f"`Gantrycal.{m.name}`" in text, m.name
        for a in (*m.inputs, *m.outputs):
            assert a.name in text, (m.name, a.name)


def test_serve_opcua_address_and_public_bind(capsys):
    from cli.errors import CommandError
    from cli.main import build_parser, main
    from cli.serve import opcua_url

    def url(*argv):
        return opcua_url(build_parser().parse_args(["serve", *argv]))

    assert url() == ""  # off
    assert url("--opcua") == "opc.tcp://127.0.0.1:4840"
    assert url("--opcua", "opc.tcp://localhost:4999") == "opc.tcp://localhost:4999"
    assert url("--host", "0.0.0.0", "--opcua", "--token", "t") == "opc.tcp://0.0.0.0:4840"
    assert url("--opcua", "opc.tcp://0.0.0.0:4840", "--insecure") == "opc.tcp://0.0.0.0:4840"
    with pytest.raises(CommandError, match="refusing to serve OPC UA on 0.0.0.0 without a token"):
        url("--opcua", "opc.tcp://0.0.0.0:4840")
    with pytest.raises(CommandError, match="must be opc.tcp://HOST:PORT"):
        url("--opcua", "http://127.0.0.1:4840")
    assert main(["serve", "--opcua", "opc.tcp://10.1.2.3:4840"]) == 2
    assert "gantrycal serve: refusing to serve OPC UA on 10.1.2.3" in capsys.readouterr().err


def test_opcua_sentences_have_both_templates():
    import re

    root = Path(__file__).resolve().parents[2]
    codes = set()
    for f in (root / "backend" / "opcua").glob("*.py"):
        codes |= set(re.findall(r'(?:message_code=|sentence\()"(\w+)"', f.read_text("utf-8")))
        codes |= set(re.findall(r'"code": "(hint_opcua\w+)"', f.read_text("utf-8")))
    assert {"err_opcua_no_session", "err_opcua_no_station_due"} <= codes
    for lang in ("en", "zh-CN"):
        cat = wizard_keys(lang)
        assert not [c for c in codes if f"msg.{c}" not in cat], lang
        assert "na.start_session" in cat


def test_store_down_answers_503_store_unavailable_and_says_so(tmp_path, monkeypatch):
    """The database gone mid-run (PostgreSQL store, here simulated on SQLite's reads): a
    method answers what REST answers — 503 store_unavailable, BadResourceUnavailable — not
    500 internal_error, and Service.LastErrorCode says it although no session can be read."""
    from backend.store import StoreUnavailable

    with opcua_app(tmp_path) as (c, url):
        store = c.app.state.opcua.svc.store

        def down(*a, **k):
            raise StoreUnavailable("connection refused", where="postgresql://db/gantrycal")

        async def calls():
            client, plc = await connect(url)
            try:
                sid = (await plc.ok("StartSession", "", "", "bo", 0.0, ""))["SessionId"]
                monkeypatch.setattr(store, "load_session", down)
                out = await plc.call("NextMove")
                assert (out["Status"], out["HttpStatus"], out["Code"]) == (
                    ua.StatusCodes.BadResourceUnavailable, 503, "store_unavailable")
                rest = c.get(f"{API}/sessions/{sid}")
                assert rest.status_code == 503 and out["Message"] == rest.json()["message"]
                assert json.loads(out["Detail"])["retry_after_s"] == 2
                assert await plc.read("Service.LastErrorCode") == "store_unavailable"
                assert await plc.read("Session.Id") == sid  # the last values read are kept
                monkeypatch.undo()  # the database is back: the calls and variables work
                await plc.ok("RecordTouch", "A", True, ua.Variant([], ua.VariantType.Double))
                assert await plc.read("Service.LastErrorCode") == ""
                assert await plc.read("Session.Corner") == "B"
            finally:
                await client.disconnect()

        asyncio.run(calls())


@pytest.mark.parametrize("kind", ["sqlite", "postgresql"])
def test_calibration_variables_follow_another_process(kind, tmp_path, request):
    """An accept or activation by another cell or `gantrycal registry activate` (another
    store object on the same database): the Calibrations.* variables follow, as /transform
    does (PostgreSQL: NOTIFY; SQLite: its data_version, polled every second)."""
    from backend.store import SessionRec, open_store

    from .test_store_pg_ops import CAL

    store = request.getfixturevalue("pg_url") if kind == "postgresql" else None
    extra = {"store": store, "cell_id": "cell-1"} if store else {}
    if store:
        open_store(store, data_dir=tmp_path / "desk", upgrade=True).close()
    with opcua_app(tmp_path, **extra) as (c, url):
        desk = open_store(store or tmp_path / "data", data_dir=tmp_path / "desk",
                          cell_id="desk")
        now = 1.0e9
        rec = desk.create_session(SessionRec(id="s1", created_at=now, updated_at=now,
                                             revision=1, state="touching",
                                             setup={"board": {}, "robot_id": "r",
                                                    "camera_id": "c"}))
        _, first = desk.save_session(rec, 1, {**CAL, "name": "first", "accepted_by": "ada"})

        async def calls():
            client, plc = await connect(url)
            try:
                await wait_for(lambda: _has(plc, "Calibrations.r.c.Id", first),
                               what="the other process's accept")
                _, second = desk.save_session(rec, 2, {**CAL, "accepted_by": "bob"})
                await wait_for(lambda: _has(plc, "Calibrations.r.c.Id", second),
                               what="the second accept")
                before = await plc.read("Service.ChangeCount")
                desk.activate_calibration(first, actor="carol")
                if kind == "sqlite":  # /transform's poll may see the commit first
                    with contextlib.suppress(Exception):
                        c.post(f"{API}/transform", json={"points": [[1.0, 2.0, 3.0]],
                                                         "tcp": [0.0, 0.0, 0.0]})
                await wait_for(lambda: _has(plc, "Calibrations.r.c.Id", first),
                               what="the activation from the desk")
                assert await plc.read("Service.ChangeCount") > before
                assert await plc.read("Calibrations.r.c.AcceptedBy") == "ada"
            finally:
                await client.disconnect()

        try:
            asyncio.run(calls())
        finally:
            desk.close()


async def _has(plc: Plc, name: str, value) -> bool:
    try:
        return await plc.read(name) == value
    except ua.UaError:  # the node is made when the pair first has an active calibration
        return False
