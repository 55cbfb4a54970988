"""``gantrycal serve``: the calibration service (REST API + wizard, optionally OPC UA).

``gantrycal serve [--host --port --data-dir --source sim|folder|upload --folder DIR --token T
--insecure --opcua [opc.tcp://HOST:PORT] --store postgresql://… --cell-id C
--fallback-sqlite --trusted-proxy ADDR_OR_CIDR … --proxy-header x-forwarded-for|forwarded]``;
binding to a non-loopback address needs a token (``--token`` or
``GANTRYCAL_TOKEN``) unless ``--insecure`` is given (docs/api.md, docs/plc.md). Every refusal
is checked before anything starts and exits 2 with the fix.
"""

from __future__ import annotations

import argparse
import logging
import os
import socket
import sys
from pathlib import Path

from .db import store_url_refusal
from .errors import CommandError
from .say import say


def add_parser(sub) -> None:
    from backend.config import SOURCES

    p = sub.add_parser("serve", help="run the calibration service (REST API + wizard)",
                       description="Run the calibration service (REST API + wizard).")
    # defaults from the GANTRYCAL_* environment (backend/config.py), read when the parser is made
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    p.add_argument("--data-dir", type=Path,
                   default=Path(os.environ.get("GANTRYCAL_DATA_DIR", "data")),
                   help="where sessions and captures are kept (default ./data)")
    p.add_argument("--source", choices=SOURCES, default=os.environ.get("GANTRYCAL_SOURCE", "sim"),
                   help="camera source: sim (built-in simulated rig), folder, upload")
    p.add_argument("--folder", type=Path, default=os.environ.get("GANTRYCAL_FOLDER"),
                   help="folder source: directory where the camera drops image+cloud pairs")
    p.add_argument("--token", default=os.environ.get("GANTRYCAL_TOKEN"),
                   help="bearer token required on writes and /transform "
                   "(default: $GANTRYCAL_TOKEN)")
    p.add_argument("--insecure", action="store_true",
                   help="allow a non-loopback bind without a token")
    p.add_argument("--cors-origin", action="append", default=[],
                   help="allow this browser origin (CORS is closed by default); repeatable")
    p.add_argument("--max-upload-mb", type=float, default=64.0, help="request size cap")
    p.add_argument("--sim-seed", type=int, default=0, help="seed of the simulated rig")
    p.add_argument("--no-viewer", action="store_true", help="do not start the 3D viewer")
    p.add_argument("--viewer-port", type=int, default=8080,
                   help="internal port of the 3D viewer (127.0.0.1 only; relayed at /viser/)")
    from backend.config import env_flag

    p.add_argument("--require-operator", action=argparse.BooleanOptionalAction,
                   default=env_flag("GANTRYCAL_REQUIRE_OPERATOR", True),
                   help="refuse sessions without an operator name and accepting without who "
                   "accepts (default; --no-require-operator or GANTRYCAL_REQUIRE_OPERATOR=0 "
                   "for a test bench)")
    p.add_argument("--opcua", nargs="?", const="", default=None, metavar="opc.tcp://HOST:PORT",
                   help="also serve OPC UA for PLCs (docs/plc.md); default address "
                   "opc.tcp://<--host>:4840")
    p.add_argument("--header-timeout", type=float, default=10.0,
                   help="seconds a client has to send a request's headers (slow-loris guard)")
    p.add_argument("--body-idle-timeout", type=float, default=10.0,
                   help="seconds between two parts of a request body before it is dropped")
    p.add_argument("--max-concurrent-uploads", type=int, default=2,
                   help="large uploads (> 1 MB) read at once; one more is answered 503")
    p.add_argument("--upload-rate", type=float, default=2.0,
                   help="large uploads per second from one client, after 10 at once; one "
                   "more is answered 429 (0: no limit)")
    p.add_argument("--import-share", type=float, default=0.2,
                   help="share of the time one client's bundle imports may keep the server "
                   "busy, after 30 s of imports at once; one more is answered 429 (0: no "
                   "limit)")
    from backend.trusted_proxies import HEADERS

    p.add_argument("--trusted-proxy", action="append", default=None, metavar="ADDR_OR_CIDR",
                   help="a reverse proxy or PLC gateway (address or CIDR network) whose "
                   "forwarding header names the client of the per-client upload/import "
                   "limits; repeatable (default $GANTRYCAL_TRUSTED_PROXIES, comma-separated; "
                   "none: the client is the connection's address)")
    p.add_argument("--proxy-header", choices=HEADERS,
                   default=os.environ.get("GANTRYCAL_PROXY_HEADER", HEADERS[0]).strip().lower(),
                   help="the one forwarding header believed from a trusted proxy (default "
                   "x-forwarded-for; forwarded: RFC 7239 'Forwarded: for=')")
    p.add_argument("--store", default=os.environ.get("GANTRYCAL_STORE"),
                   help="postgresql://user:pass@host/db: the plant's calibration registry "
                   "(default $GANTRYCAL_STORE; else SQLite in --data-dir)")
    p.add_argument("--cell-id", default=os.environ.get("GANTRYCAL_CELL_ID"),
                   help="this cell's name in the registry's records and audit "
                   "(default $GANTRYCAL_CELL_ID, else the host name)")
    p.add_argument("--fallback-sqlite", action="store_true",
                   help="if the database is unreachable at start-up, run on --data-dir's "
                   "SQLite (said in /health) instead of refusing to start")
    p.add_argument("--log-level", default="info",
                   choices=["critical", "error", "warning", "info", "debug"])
    p.set_defaults(run=run)


def _port_taken(host: str, port: int) -> str | None:
    """Why ``host:port`` cannot be bound (the OS error), or None when it is free."""
    if port == 0:
        return None
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as e:
            return e.strerror or str(e)
    return None


def opcua_url(args) -> str:
    """The --opcua address ('' when off).

    Raises
    ------
    CommandError
        A malformed address, or a non-loopback one without a token.
    """
    from backend.config import is_loopback_host

    if args.opcua is None:
        return ""
    from backend.opcua.server import DEFAULT_PORT, parse_url

    host = args.host if ":" not in args.host else f"[{args.host}]"
    url = args.opcua or f"opc.tcp://{host}:{DEFAULT_PORT}"
    try:
        opc_host, _ = parse_url(url)
    except ValueError as e:
        raise CommandError.wrapping(e) from None
    if not is_loopback_host(opc_host) and not args.token and not args.insecure:
        raise CommandError(message_code="cli_serve_opcua_needs_token", params={"host": opc_host},
                           hint_code="cli_hint_token")
    return url


def _data_dir_problem(data_dir: Path) -> CommandError | None:
    """Why the server cannot store anything in ``data_dir`` (read-only, full, ...), or None."""
    import errno

    try:
        data_dir.mkdir(parents=True, exist_ok=True)
        probe = data_dir / f".gantrycal-write-probe-{os.getpid()}"
        probe.write_bytes(b"x")
        probe.unlink()
    except OSError as e:
        code = {errno.EROFS: "cli_data_dir_read_only", errno.ENOSPC: "cli_data_dir_full",
                errno.EACCES: "cli_data_dir_denied"}.get(e.errno, "cli_data_dir_unwritable")
        return CommandError(message_code=code,
                            params={"path": str(data_dir), "reason": e.strerror or str(e)},
                            hint_code="cli_hint_data_dir")
    return None


def settings_from_args(args):
    """The server's :class:`~backend.config.Settings` of the ``serve`` flags.

    Raises
    ------
    CommandError
        A public bind without a token, a store that is not a PostgreSQL URL, a bad --opcua,
        ``--source folder`` without ``--folder``, an unwritable data folder, a taken port.
    """
    from backend.config import MB, Settings, is_loopback_host

    if not is_loopback_host(args.host) and not args.token and not args.insecure:
        raise CommandError(message_code="cli_serve_needs_token", params={"host": args.host},
                           hint_code="cli_hint_token")
    if args.store and not args.store.startswith(("postgresql://", "postgres://")):
        raise store_url_refusal(args.store)
    url = opcua_url(args)
    if args.source == "folder" and args.folder is None:
        raise CommandError(message_code="cli_serve_folder_needs_dir")
    settings = Settings(
        host=args.host, port=args.port, data_dir=args.data_dir, source=args.source,
        folder=args.folder, token=args.token or None, insecure=args.insecure,
        cors_origins=tuple(args.cors_origin), max_upload_bytes=int(args.max_upload_mb * MB),
        sim_seed=args.sim_seed, viewer=not args.no_viewer, viewer_port=args.viewer_port,
        log_level=args.log_level, opcua_url=url or None,
        header_timeout_s=args.header_timeout,
        max_concurrent_uploads=args.max_concurrent_uploads, upload_rate_per_s=args.upload_rate,
        import_share=args.import_share,
        trusted_proxies=(args.trusted_proxy if args.trusted_proxy is not None
                         else os.environ.get("GANTRYCAL_TRUSTED_PROXIES", "")),
        proxy_header=args.proxy_header,
        body_idle_timeout_s=args.body_idle_timeout, require_operator=args.require_operator,
        store=args.store or None,
        cell_id=args.cell_id or socket.gethostname(), store_fallback=args.fallback_sqlite,
    )
    problem = _data_dir_problem(settings.data_dir)
    if problem:
        raise problem
    taken = _port_taken(args.host, args.port)
    if taken:
        raise CommandError(
            message_code="cli_serve_port_taken",
            params={"port": str(args.port), "host": args.host, "reason": taken},
            hint_code="cli_hint_port_taken",
            hint_params={"make": f"make run PORT={args.port + 1}",
                         "command": f"gantrycal serve --port {args.port + 1}"})
    return settings


def run(args) -> int:
    settings = settings_from_args(args)
    import uvicorn

    from backend.app import create_app
    from backend.http_limits import uvicorn_options
    from backend.migrations import SchemaError
    from backend.store import StoreUnavailable

    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    # the 3D viewer's own websocket server would log its internal port: not a URL to open
    logging.getLogger("websockets").setLevel(max(logging.WARNING, logging.getLogger().level))
    try:
        app = create_app(settings)
    except StoreUnavailable as e:
        raise CommandError(message_code="cli_serve_store_unreachable",
                           params={"where": e.where, "reason": e.reason},
                           hint_code="cli_hint_store_unreachable",
                           code="store_unavailable") from None
    except SchemaError as e:
        raise CommandError.wrapping(e, code=e.code) from None
    store = app.state.store
    if store.fallback_reason:
        print(say("cli_serve_fallback", reason=store.fallback_reason), file=sys.stderr,
              flush=True)
    shown = "127.0.0.1" if args.host in ("0.0.0.0", "") else args.host
    host = f"[{shown}]" if ":" in shown else shown
    url = f"http://{host}:{args.port}/"
    auth = say("cli_serve_token_required" if settings.token else "cli_serve_no_token")
    where = store.describe().get("url") or "sqlite"
    print(say("cli_serve_serving", url=url, source=settings.source,
              data=str(settings.data_dir.resolve()), store=where, cell=settings.cell_id,
              auth=auth), flush=True)
    print(f"\n  {say('cli_serve_open_wizard', url=url)}\n", flush=True)
    if settings.opcua_url:
        print(say("cli_serve_opcua", url=settings.opcua_url), flush=True)
    uvicorn.run(app, host=args.host, port=args.port, log_level=args.log_level,
                timeout_graceful_shutdown=3, **uvicorn_options(settings))
    return 0
