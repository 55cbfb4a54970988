"""The OPC UA server in the service's process: asyncua on the app's event loop.

One address space per server, namespace ``urn:gantrycal`` (:mod:`.nodes`, :mod:`.methods`).
Security as the HTTP side: with a token, methods need username/password (any user name, the
token as password) over Basic256Sha256 SignAndEncrypt; anonymous clients (and any client on
the unencrypted endpoint) read and subscribe only. Without a token everything is open, as the
REST API is. The server's certificate and key are created on first start in
``<data-dir>/opcua/`` and kept (renewed when expired); client certificates placed in
``<data-dir>/opcua/trusted/`` make a trust list (empty: any client certificate).

Changes of any session, TCP or calibration (over REST or OPC UA) come from the service's
event broker; each refreshes the variables (data-change notifications) and fires a
BaseEventType event from the ``Gantrycal`` object with the next action as its message.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import hmac
import json
import logging
import math
import os
import socket
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from asyncua import Server, ua
from asyncua.common.utils import ServiceError
from asyncua.crypto.cert_gen import (
    dump_private_key_as_pem,
    generate_private_key,
    setup_self_signed_certificate,
)
from asyncua.crypto.permission_rules import USER_TYPES, PermissionRuleset, User, UserRole
from asyncua.server.user_managers import UserManager
from cryptography import x509
from cryptography.hazmat.primitives.serialization import Encoding
from cryptography.x509.oid import ExtendedKeyUsageOID

import calib_core
from calib_core.errors import CalibError, InvalidValueError

from ..config import Settings
from ..errors import NotFound
from ..service import Service
from ..store import StoreUnavailable
from . import methods, moves, nodes

log = logging.getLogger("gantrycal.backend.opcua")

NAMESPACE = "urn:gantrycal"
APPLICATION_URI = "urn:gantrycal:server"
DEFAULT_PORT = 4840
DEFAULT_URL = f"opc.tcp://127.0.0.1:{DEFAULT_PORT}"
ROOT = "Gantrycal"

_READ_TYPES = {ua.NodeId(t) for t in USER_TYPES} - {
    ua.NodeId(ua.ObjectIds.WriteRequest_Encoding_DefaultBinary),
    ua.NodeId(ua.ObjectIds.CallRequest_Encoding_DefaultBinary),
}
_ALL_TYPES = {ua.NodeId(t) for t in USER_TYPES}


class _Rules(PermissionRuleset):
    """Reads, browsing and subscriptions for everyone; Call and Write for ``writers`` only."""

    def __init__(self, writers: set[UserRole]) -> None:
        self.writers = writers

    def check_validity(self, user, action_type_id, body) -> bool:
        if action_type_id in _READ_TYPES:
            return True
        return action_type_id in _ALL_TYPES and user.role in self.writers


class _TokenUsers(UserManager):
    """Anonymous → the read-only role; username + password (any name, the token) → writer.

    With a token, a username is refused on the unencrypted endpoint: ``certificate`` is the
    client's channel certificate, present only on the Basic256Sha256 SignAndEncrypt one."""

    def __init__(self, token: str | None) -> None:
        self.token = token

    def get_user(self, iserver, username=None, password=None, certificate=None):
        if username is None and password is None:
            return User(role=UserRole.Anonymous)
        if self.token is None:
            return User(role=UserRole.User, name=username)
        if not certificate:
            log.warning("OPC UA: refused user %r on the unencrypted endpoint", username)
            return None  # → BadUserAccessDenied
        if password and hmac.compare_digest(str(password).encode(), self.token.encode()):
            return User(role=UserRole.User, name=username)
        log.warning("OPC UA: refused user %r (wrong password)", username)
        return None


class _Server(Server):
    """asyncua's Server offering only anonymous login on the unencrypted endpoint (token)."""

    anonymous_only_unencrypted = False

    def _set_endpoints(self, policy, mode, level) -> None:
        saved = self.iserver.supported_tokens
        if self.anonymous_only_unencrypted and mode == ua.MessageSecurityMode.None_:
            self.iserver.supported_tokens = (ua.AnonymousIdentityToken,)
        try:
            super()._set_endpoints(policy, mode, level)
        finally:
            self.iserver.supported_tokens = saved


async def ensure_certificate(folder: Path, host: str) -> tuple[Path, Path]:
    """The server's (certificate DER, private key PEM) in ``folder``: made on first start."""
    folder.mkdir(parents=True, exist_ok=True)
    key, cert = folder / "server_key.pem", folder / "server_cert.der"
    if not key.is_file():  # written 0600 from the first byte (asyncua would use the umask)
        pem = dump_private_key_as_pem(generate_private_key())
        fd = os.open(key, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(pem)
    # makes the certificate if missing, expired or not for this host (the key is kept)
    await setup_self_signed_certificate(
        key, cert, APPLICATION_URI, host, [ExtendedKeyUsageOID.SERVER_AUTH],
        {"organizationName": "gantrycal"})
    return cert, key


def _trusted_ders(folder: Path) -> set[bytes]:
    """The client certificates (DER bytes) in ``folder`` (``.der``, ``.pem``, ``.crt``)."""
    out = set()
    for f in sorted(folder.glob("*")) if folder.is_dir() else ():
        if f.suffix.lower() not in (".der", ".pem", ".crt"):
            continue
        try:
            data = f.read_bytes()
            cert = (x509.load_pem_x509_certificate(data) if data.lstrip().startswith(b"-----")
                    else x509.load_der_x509_certificate(data))
        except (OSError, ValueError):
            log.warning("OPC UA: %s is not a certificate; ignored", f)
            continue
        out.add(cert.public_bytes(Encoding.DER))
    return out


def client_certificate_check(folder: Path):
    """The asyncua certificate validator of the trust list ``folder/trusted``.

    An empty (or missing) list accepts every client certificate (the token authorises, as on
    HTTP); otherwise only the certificates in it, read again at every connection, so dropping
    a file there needs no restart. A refused certificate is copied to ``folder/rejected``
    (move it to ``trusted`` to accept that client)."""
    trusted_dir, rejected_dir = folder / "trusted", folder / "rejected"

    async def validate(cert, app_description) -> None:
        trusted = await asyncio.to_thread(_trusted_ders, trusted_dir)
        der = cert.public_bytes(Encoding.DER)
        if not trusted or der in trusted:
            return
        name = hashlib.sha1(der).hexdigest()[:16]
        with contextlib.suppress(OSError):
            rejected_dir.mkdir(parents=True, exist_ok=True)
            (rejected_dir / f"{name}.der").write_bytes(der)
        log.warning("OPC UA: refused the client certificate of %s (not in %s; copied to %s)",
                    getattr(app_description, "ApplicationUri", "?"), trusted_dir,
                    rejected_dir / f"{name}.der")
        raise ServiceError(ua.StatusCodes.BadCertificateUntrusted)

    return validate


class OpcUaListenError(CalibError, RuntimeError):
    """The OPC UA server cannot open its port (in use, no permission): a catalog sentence,
    still the ``RuntimeError`` the start-up path raised before."""

    code = "opcua_listen"


def parse_url(url: str) -> tuple[str, int]:
    """``opc.tcp://HOST:PORT`` → (host, port); raises ValueError with the reason."""
    u = urlparse(url)
    if u.scheme != "opc.tcp" or not u.hostname:
        raise InvalidValueError(message_code="err_opcua_url", params={"url": repr(url)},
                                field="opcua")
    return u.hostname, u.port or DEFAULT_PORT


class OpcUaServer:
    """The address space over one Service; :func:`start_opcua` makes and starts one."""

    def __init__(self, svc: Service, settings: Settings, url: str) -> None:
        self.svc = svc
        self.settings = settings
        self.host, self.port = parse_url(url)
        h = f"[{self.host}]" if ":" in self.host else self.host
        self.url = f"opc.tcp://{h}:{self.port}"
        self.server: _Server | None = None
        self.ns = 0
        self._session_id: str | None = None
        self._busy = 0
        self._capturing = False  # an automatic capture on arrival is running
        self._last_error: dict = {}
        self._change_count = 0
        self._written: dict[str, str] = {}
        self._vars: dict[str, tuple[Any, nodes.VarSpec]] = {}
        self._pairs: dict[tuple[str, str], Any] = {}
        self._dirty: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tasks: list[asyncio.Task] = []
        self._queue = None
        self._evgen = None
        self._root = None

    # ------------------------------------------------------------------ for the handlers
    @property
    def session_id(self) -> str | None:
        return self._session_id

    def select(self, session_id: str) -> None:
        self._session_id = session_id
        self._kick()

    def require_session(self) -> str:
        sid = self._session_id
        if sid is None:
            raise NotFound(code="no_active_session", message_code="err_opcua_no_session",
                           hint_items=[{"code": "hint_opcua_start_session", "params": {},
                                        "message": "call StartSession first"}])
        return sid

    def default_robot_id(self) -> str:
        rec = self.svc.store.load_session(self._session_id) if self._session_id else None
        return (rec.setup.get("robot_id") if rec else None) or "default"

    def next_station(self, session_id: str) -> str:
        rec = self.svc.store.load_session(session_id)
        return moves.next_station(self.svc, rec)[0] if rec else ""

    def next_action(self) -> dict | None:
        sid = self._session_id
        if sid is None:
            return None
        try:
            return self.svc.sessions.get_session(sid)["next_action"]
        except NotFound:
            return None

    def busy_begin(self) -> None:
        self._busy += 1
        self._kick()

    def busy_end(self) -> None:
        self._busy -= 1
        self._kick()

    def set_last_error(self, body: dict) -> None:
        self._last_error = {"code": body.get("code", ""), "message": body.get("message", "")}
        self._kick()

    def _kick(self) -> None:
        if self._loop is None or self._dirty is None:
            return
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if running is self._loop:
            self._dirty.set()
        else:
            self._loop.call_soon_threadsafe(self._dirty.set)

    # ------------------------------------------------------------------ start / stop
    async def start(self) -> None:
        if self.settings.log_level != "debug":  # asyncua logs every call's arguments at INFO
            logging.getLogger("asyncua").setLevel(logging.WARNING)
        self._loop = asyncio.get_running_loop()
        self._dirty = asyncio.Event()
        self._sync_lock = asyncio.Lock()
        token = self.settings.token
        server = _Server(user_manager=_TokenUsers(token))
        await server.init()
        server.set_endpoint(self.url)
        server.set_server_name("gantrycal")
        await server.set_application_uri(APPLICATION_URI)
        await server.set_build_info(NAMESPACE, "gantrycal", "gantrycal", calib_core.__version__,
                                    "0", _now())
        cert, key = await ensure_certificate(self.settings.data_dir / "opcua",
                                             socket.gethostname())
        await server.load_certificate(cert)
        await server.load_private_key(key)
        (self.settings.data_dir / "opcua" / "trusted").mkdir(exist_ok=True)
        server.set_certificate_validator(client_certificate_check(self.settings.data_dir / "opcua"))
        writers = {UserRole.User} if token else {UserRole.User, UserRole.Anonymous}
        server.set_security_policy([ua.SecurityPolicyType.NoSecurity,
                                    ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt],
                                   permission_ruleset=_Rules(writers))
        server.anonymous_only_unencrypted = bool(token)
        server.set_identity_tokens([ua.AnonymousIdentityToken, ua.UserNameIdentityToken])
        self.ns = await server.register_namespace(NAMESPACE)
        self.server = server
        await self._build()
        self._initial_session()
        try:
            await server.start()
        except OSError as e:
            raise OpcUaListenError(message_code="err_opcua_listen",
                                   params={"url": self.url, "reason": str(e.strerror or e)},
                                   hint_code="hint_opcua_listen") from None
        self._queue = self.svc.events.subscribe(None)
        self._tasks = [asyncio.create_task(self._follow_events()),
                       asyncio.create_task(self._refresher()),
                       asyncio.create_task(self._poll_elsewhere())]
        # an accept or activation by another cell or the desk: the Calibrations.* follow
        self.svc.store.watch_calibrations(self._changed_elsewhere)
        await self.sync()
        log.info("OPC UA server on %s (namespace %s = ns=%d; %s)", self.url, NAMESPACE,
                 self.ns, "username/password + Basic256Sha256 for methods" if token
                 else "no token: open")

    async def stop(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        self._tasks = []
        if self._queue is not None:
            self.svc.events.unsubscribe(self._queue)
            self._queue = None
        if self.server is not None:
            await self.server.stop()
            self.server = None

    # ------------------------------------------------------------------ address space
    def nodeid(self, name: str) -> ua.NodeId:
        return ua.NodeId(name, self.ns)

    async def _build(self) -> None:
        server = self.server
        root = await server.nodes.objects.add_object(self.nodeid(ROOT), f"{self.ns}:{ROOT}")
        self._root = root
        folders: dict[str, Any] = {}
        for spec in nodes.SERVICE_VARS:
            folder, _, leaf = spec.name.rpartition(".")
            if folder not in folders:
                folders[folder] = await root.add_folder(self.nodeid(folder),
                                                        f"{self.ns}:{folder}")
            await self._add_var(folders[folder], spec.name, leaf, spec,
                                nodes.service_values(None, busy=False, change_count=0,
                                                     last_error={}, auth_required=False,
                                                     tcp=None, robot_id="", station="",
                                                     stations_planned=0)[spec.name])
        self._cal_folder = await root.add_folder(self.nodeid(nodes.CALIBRATIONS_FOLDER),
                                                 f"{self.ns}:{nodes.CALIBRATIONS_FOLDER}")
        for spec in methods.METHODS:
            await root.add_method(
                self.nodeid(f"{ROOT}.{spec.name}"), f"{self.ns}:{spec.name}",
                methods.make_callback(self, spec),
                [methods.argument(a) for a in spec.inputs],
                [methods.argument(a) for a in (*methods.COMMON_OUTPUTS, *spec.outputs)])
        await root.write_attribute(ua.AttributeIds.EventNotifier,
                                   ua.DataValue(ua.Variant(1, ua.VariantType.Byte)))
        self._evgen = await server.get_event_generator(ua.ObjectIds.BaseEventType, root)

    async def _add_var(self, parent, node_name: str, leaf: str, spec: nodes.VarSpec, value):
        var = await parent.add_variable(self.nodeid(node_name), f"{self.ns}:{leaf}",
                                        _variant(spec, value))
        if spec.length:
            await var.write_attribute(ua.AttributeIds.ValueRank, ua.DataValue(
                ua.Variant(ua.ValueRank.OneDimension, ua.VariantType.Int32)))
            await var.write_attribute(ua.AttributeIds.ArrayDimensions, ua.DataValue(
                ua.Variant([spec.length], ua.VariantType.UInt32)))
        await var.write_attribute(ua.AttributeIds.Description, ua.DataValue(
            ua.Variant(ua.LocalizedText(spec.doc), ua.VariantType.LocalizedText)))
        self._vars[node_name] = (var, spec)
        self._written[node_name] = _key(value)

    async def _add_pair(self, robot_id: str, camera_id: str) -> None:
        prefix = nodes.pair_prefix(robot_id, camera_id)
        robot_name = prefix.rsplit(".", 1)[0]
        robot = self._pairs.get((robot_id, None))
        if robot is None:
            robot = await self._cal_folder.add_folder(self.nodeid(robot_name),
                                                      ua.QualifiedName(robot_id, self.ns))
            self._pairs[(robot_id, None)] = robot
        folder = await robot.add_object(self.nodeid(prefix),
                                        ua.QualifiedName(camera_id, self.ns))
        empty = nodes.calibration_values(None)
        for spec in nodes.CALIBRATION_VARS:
            await self._add_var(folder, f"{prefix}.{spec.name}", spec.name, spec,
                                empty[spec.name])
        self._pairs[(robot_id, camera_id)] = folder

    # ------------------------------------------------------------------ following changes
    def _initial_session(self) -> None:
        sessions = self.svc.store.list_sessions()
        if sessions:
            self._session_id = max(sessions, key=lambda s: s["updated_at"])["id"]

    def _apply(self, ev: dict) -> None:
        self._change_count += 1
        if ev.get("type") == "plc":  # the automatic capture on arrival (backend/plc_plan.py)
            self._capturing = ev.get("what") == "capturing"
            if ev.get("what") == "capture_failed":
                err = ev.get("error") or {}
                self._last_error = {"code": err.get("code", ""),
                                    "message": err.get("message", "")}
            elif ev.get("what") == "captured":
                self._last_error = {}
        if ev.get("type") == "session" and ev.get("session_id"):
            if ev.get("what") == "deleted":
                if ev["session_id"] == self._session_id:
                    self._session_id = None
                    self._initial_session()
            else:
                self._session_id = ev["session_id"]

    def _changed_elsewhere(self) -> None:
        """The active calibrations may have changed in another process (PostgreSQL NOTIFY;
        called from the store's listening thread): count it as a change and refresh."""
        loop = self._loop
        if loop is None or self.server is None:
            return
        with contextlib.suppress(RuntimeError):  # the loop is closed: the server is gone
            loop.call_soon_threadsafe(self._count_change)

    def _count_change(self) -> None:
        self._change_count += 1
        if self._dirty is not None:
            self._dirty.set()

    async def _poll_elsewhere(self, every_s: float = 1.0) -> None:
        """A store without notifications (SQLite, `gantrycal registry activate` on its data
        dir): ask it every ``every_s`` whether another process committed."""
        reg = self.svc.registry
        seen = reg.generation
        while True:
            await asyncio.sleep(every_s)
            with contextlib.suppress(Exception):  # a store that is down: asked again later
                await asyncio.to_thread(reg.poll_elsewhere)
            if reg.generation != seen:  # also when /transform's poll saw it first
                seen = reg.generation
                self._count_change()

    async def _follow_events(self) -> None:
        while True:
            self._apply(await self._queue.get())
            self._dirty.set()

    async def sync(self) -> None:
        """Take in the events already published, then bring every variable up to date (a
        method answers after this: its effects are readable when the call returns)."""
        q = self._queue
        while q is not None and not q.empty():
            self._apply(q.get_nowait())
        async with self._sync_lock:
            await self._refresh()

    async def _refresher(self) -> None:
        while True:
            await self._dirty.wait()
            self._dirty.clear()
            try:
                await self.sync()
            except StoreUnavailable as e:  # the next change retries
                log.warning("OPC UA: variables not refreshed, the store is down: %s", e.reason)
            except Exception:  # the next change retries; never take the server down
                log.exception("OPC UA: refreshing the variables failed")

    def _read(self) -> tuple[dict[str, Any], dict[tuple[str, str], dict]]:
        """Every variable's value (runs in a worker thread: store reads)."""
        svc = self.svc
        sid = self._session_id
        view = rec = None
        if sid is not None:
            rec = svc.store.load_session(sid)
            view = svc.views.view(rec) if rec is not None else None
        station, planned = moves.next_station(svc, rec) if rec is not None else ("", 0)
        robot_id = (rec.setup.get("robot_id") if rec else None) or "default"
        values = nodes.service_values(
            view, busy=self._busy > 0 or self._capturing, change_count=self._change_count,
            last_error=self._last_error, auth_required=bool(self.settings.token),
            tcp=svc.robot.latest(robot_id), robot_id=robot_id, station=station,
            stations_planned=planned)
        cals = {(c.robot_id, c.camera_id): c.to_dict()
                for c in svc.store.active_calibrations()}
        return values, cals

    def _store_free_values(self) -> dict[str, Any]:
        """The variables that need no store read: written while the database is down, so a
        PLC still sees the refusal (``store_unavailable``) in Service.LastErrorCode."""
        values = nodes.service_values(
            None, busy=self._busy > 0 or self._capturing, change_count=self._change_count,
            last_error=self._last_error, auth_required=bool(self.settings.token), tcp=None,
            robot_id="", station="", stations_planned=0)
        return {k: values[k] for k in _STORE_FREE}

    async def _refresh(self) -> None:
        try:
            values, cals = await asyncio.to_thread(self._read)
        except StoreUnavailable:  # keep the last values read; say why the calls are refused
            await self._write(self._store_free_values())
            raise
        for pair in cals:
            if pair not in self._pairs:
                await self._add_pair(*pair)
        for pair in [p for p in self._pairs if p[1] is not None]:
            prefix = nodes.pair_prefix(*pair)
            for k, v in nodes.calibration_values(cals.get(pair)).items():
                values[f"{prefix}.{k}"] = v
        changed = await self._write(values)
        if changed and self._evgen is not None:
            self._evgen.event.Severity = 100
            await self._evgen.trigger(message=values["Service.NextActionMessage"])

    async def _write(self, values: dict[str, Any]) -> bool:
        """Write the values that changed; True if one other than the TCP time or Busy did."""
        changed = False
        for name, value in values.items():
            key = _key(value)
            if self._written.get(name) == key:
                continue
            var, spec = self._vars[name]
            await var.write_value(_variant(spec, value))
            self._written[name] = key
            changed = changed or name not in ("Robot.LastTcpTime", "Service.Busy")
        return changed


#: the variables :meth:`OpcUaServer._store_free_values` writes while the database is down
_STORE_FREE = ("Service.Busy", "Service.ChangeCount", "Service.LastErrorCode",
               "Service.LastErrorMessage", "Service.AuthRequired")


def _now():
    from datetime import UTC, datetime

    return datetime.now(UTC)



def _variant(spec: nodes.VarSpec, value) -> ua.Variant:
    vt = getattr(ua.VariantType, spec.vtype)
    if spec.vtype == "DateTime" and value is None:
        return ua.Variant(None, vt)
    if spec.length:
        return ua.Variant([float(v) for v in value], vt, is_array=True)
    return ua.Variant(value, vt)


def _key(value) -> str:
    """Comparable form of a value (NaN equal to NaN)."""
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    return json.dumps(value, default=str)


async def start_opcua(svc: Service, settings: Settings) -> OpcUaServer:
    """Start the OPC UA server of ``settings.opcua_url`` on the running loop."""
    srv = OpcUaServer(svc, settings, settings.opcua_url or DEFAULT_URL)
    await srv.start()
    return srv
