"""The ``gantrycal`` console script: ``serve`` here, every other subcommand in calib_core.

``gantrycal serve [--host --port --data-dir --source sim|folder|upload --folder DIR --token T
--insecure --opcua [opc.tcp://HOST:PORT] --store postgresql://… --cell-id C
--fallback-sqlite]`` starts the calibration service (and an OPC UA server for PLCs,
docs/plc.md); binding to a non-loopback address needs a token (``--token`` or
``GANTRYCAL_TOKEN``) unless ``--insecure`` is given. ``gantrycal db …`` and
``gantrycal registry …`` are in backend/registry_cli.py.
"""

from __future__ import annotations

import argparse
import logging
import os
import socket
import sys
from pathlib import Path

from .config import MB, SOURCES, Settings, env_flag, is_loopback_host


def _serve_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="gantrycal serve",
        description="Run the calibration service (REST API + wizard).",
    )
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
    return p


def _port_taken(host: str, port: int) -> str | None:
    """Why ``host:port`` cannot be bound (the OS error), or None when it is free."""
    import socket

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


def serve(argv: list[str]) -> int:
    args = _serve_parser().parse_args(argv)
    if not is_loopback_host(args.host) and not args.token and not args.insecure:
        print(
            f"gantrycal serve: refusing to bind {args.host} without a token: anyone on the "
            "network could change calibrations.\n"
            "  give --token T (or set GANTRYCAL_TOKEN), or --insecure if this network is "
            "trusted.",
            file=sys.stderr,
        )
        return 2
    if args.store and not args.store.startswith(("postgresql://", "postgres://")):
        print(f"gantrycal serve: --store takes a postgresql://user:pass@host/db URL, not "
              f"{args.store.split('://')[0]!r}; the local SQLite store is --data-dir DIR",
              file=sys.stderr)
        return 2
    opcua_url = _opcua_url(args)
    if opcua_url is None:
        return 2
    if args.source == "folder" and args.folder is None:
        print("gantrycal serve: --source folder needs --folder DIR", file=sys.stderr)
        return 2
    settings = Settings(
        host=args.host, port=args.port, data_dir=args.data_dir, source=args.source,
        folder=args.folder, token=args.token or None, insecure=args.insecure,
        cors_origins=tuple(args.cors_origin), max_upload_bytes=int(args.max_upload_mb * MB),
        sim_seed=args.sim_seed, viewer=not args.no_viewer, viewer_port=args.viewer_port,
        log_level=args.log_level, opcua_url=opcua_url or None,
        header_timeout_s=args.header_timeout,
        max_concurrent_uploads=args.max_concurrent_uploads,
        body_idle_timeout_s=args.body_idle_timeout, require_operator=args.require_operator,
        store=args.store or None,
        cell_id=args.cell_id or socket.gethostname(), store_fallback=args.fallback_sqlite,
    )
    problem = _data_dir_problem(settings.data_dir)
    if problem:
        print(f"gantrycal serve: the data folder {settings.data_dir} {problem}.\n"
              "  give a writable --data-dir (sessions and calibrations are stored there).",
              file=sys.stderr)
        return 2
    taken = _port_taken(args.host, args.port)
    if taken:
        print(
            f"gantrycal serve: port {args.port} on {args.host} is already in use ({taken}) — "
            "another gantrycal (or another program) is running there.\n"
            f"  stop it, or start on another port: make run PORT={args.port + 1}  "
            f"(or gantrycal serve --port {args.port + 1})",
            file=sys.stderr,
        )
        return 2
    import uvicorn

    from .app import create_app
    from .migrations import SchemaError
    from .store import StoreUnavailable

    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    # the 3D viewer's own websocket server would log its internal port: not a URL to open
    logging.getLogger("websockets").setLevel(max(logging.WARNING, logging.getLogger().level))
    try:
        app = create_app(settings)
    except StoreUnavailable as e:
        print(f"gantrycal serve: cannot open the calibration store {e.where}: {e.reason}\n"
              "  check the URL, that the database server runs and accepts this host/user, "
              "or start with --fallback-sqlite to run on this cell's local SQLite",
              file=sys.stderr)
        return 2
    except SchemaError as e:
        print(f"gantrycal serve: {e}", file=sys.stderr)
        return 2
    store = app.state.store
    if store.fallback_reason:
        print(f"gantrycal: WARNING running on the local SQLite store: {store.fallback_reason}",
              file=sys.stderr, flush=True)
    shown = "127.0.0.1" if args.host in ("0.0.0.0", "") else args.host
    host = f"[{shown}]" if ":" in shown else shown
    auth = "token required for writes" if settings.token else "no token"
    where = store.describe().get("url") or "sqlite"
    print(f"gantrycal: serving on http://{host}:{args.port}/  (API docs: /docs; source "
          f"{settings.source}; data {settings.data_dir.resolve()}; store {where}; cell "
          f"{settings.cell_id}; {auth})", flush=True)
    print(f"\n  Open the wizard in a browser:  http://{host}:{args.port}/\n", flush=True)
    if settings.opcua_url:
        print(f"gantrycal: OPC UA on {settings.opcua_url} (namespace urn:gantrycal, "
              "docs/plc.md)", flush=True)
    from .http_limits import uvicorn_options

    uvicorn.run(app, host=args.host, port=args.port, log_level=args.log_level,
                timeout_graceful_shutdown=3, **uvicorn_options(settings))
    return 0


def _opcua_url(args) -> str | None:
    """The --opcua address ('' when off), or None after printing why it is refused."""
    if args.opcua is None:
        return ""
    from .opcua.server import DEFAULT_PORT, parse_url

    host = args.host if ":" not in args.host else f"[{args.host}]"
    url = args.opcua or f"opc.tcp://{host}:{DEFAULT_PORT}"
    try:
        opc_host, _ = parse_url(url)
    except ValueError as e:
        print(f"gantrycal serve: {e}", file=sys.stderr)
        return None
    if not is_loopback_host(opc_host) and not args.token and not args.insecure:
        print(f"gantrycal serve: refusing to serve OPC UA on {opc_host} without a token: any "
              "OPC UA client on the network could change calibrations.\n"
              "  give --token T (or set GANTRYCAL_TOKEN), or --insecure if this network is "
              "trusted.", file=sys.stderr)
        return None
    return url
def _data_dir_problem(data_dir: Path) -> str | None:
    """Why the server cannot store anything in ``data_dir`` (read-only, full, ...), or None."""
    import errno

    try:
        data_dir.mkdir(parents=True, exist_ok=True)
        probe = data_dir / f".gantrycal-write-probe-{os.getpid()}"
        probe.write_bytes(b"x")
        probe.unlink()
    except OSError as e:
        return {errno.EROFS: "is on a read-only file system", errno.ENOSPC: "is on a full disk",
                errno.EACCES: "is not writable (permission denied)"}.get(
                    e.errno, f"cannot be written ({e.strerror})")
    return None


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "serve":
        return serve(argv[1:])
    if argv and argv[0] in ("db", "registry"):
        from . import registry_cli

        return (registry_cli.db_main if argv[0] == "db" else registry_cli.registry_main)(
            argv[1:])
    try:
        from calib_core import cli as core_cli
    except ImportError as e:
        if argv in ([], ["-h"], ["--help"]):
            print("usage: gantrycal serve [--host --port --data-dir --source ...]\n"
                  "(the offline commands are not installed)")
            return 0
        print(f"gantrycal: the offline commands are unavailable ({e}); `gantrycal serve` works",
              file=sys.stderr)
        return 2
    if argv in ([], ["-h"], ["--help"]):
        print("gantrycal serve   run the calibration service (gantrycal serve --help)\n"
              "gantrycal db      schema migrations (gantrycal db upgrade|status)\n"
              "gantrycal registry  list|show|activate|audit|export calibrations\n")
    return core_cli.main(argv)


if __name__ == "__main__":
    sys.exit(main())
