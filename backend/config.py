"""Server settings: one frozen dataclass, filled from the command line or the environment.

Environment variables (all optional) mirror the ``gantrycal serve`` flags:
``GANTRYCAL_TOKEN``, ``GANTRYCAL_DATA_DIR``, ``GANTRYCAL_SOURCE``, ``GANTRYCAL_FOLDER``,
``GANTRYCAL_STORE`` (a ``postgresql://`` URL), ``GANTRYCAL_CELL_ID``,
``GANTRYCAL_REQUIRE_OPERATOR`` (``0`` = ``--no-require-operator``),
``GANTRYCAL_TRUSTED_PROXIES`` (addresses / CIDR networks, comma-separated: the
``--trusted-proxy`` list), ``GANTRYCAL_PROXY_HEADER`` (``x-forwarded-for`` or ``forwarded``).
"""

from __future__ import annotations

import ipaddress
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

from calib_core.errors import InvalidValueError

from .trusted_proxies import HEADERS as PROXY_HEADERS
from .trusted_proxies import parse_trusted

Source = Literal["sim", "folder", "upload"]
SOURCES: tuple[str, ...] = ("sim", "folder", "upload")

MB = 1024 * 1024



#: the numeric limits a server may be started with: (lowest, highest) allowed, inclusive (NaN
#: fails both comparisons, so it is refused too); units as in the field names (s, bytes/s)
_RANGES = {
    "header_timeout_s": (0.1, 3600.0), "body_idle_timeout_s": (0.1, 3600.0),
    "body_min_rate_bps": (1.0, 1e12), "max_concurrent_uploads": (1, 1024),
    "upload_rate_per_s": (0.0, 1e6), "upload_burst": (1, 1_000_000),
    "import_share": (0.0, 1.0), "import_burst_s": (0.0, 86400.0),
}
@dataclass(frozen=True)
class Settings:
    """Everything the app needs to start. Sizes in bytes, lengths in mm."""

    host: str = "127.0.0.1"
    port: int = 8000
    data_dir: Path = Path("data")
    source: Source = "sim"
    #: folder source: where the camera software drops ``<stem>.png`` + ``<stem>.npy`` pairs
    folder: Path | None = None
    #: bearer token required on every write and on /transform (None = no auth)
    token: str | None = None
    insecure: bool = False
    #: largest request body for a station upload / any other request
    max_upload_bytes: int = 64 * MB
    #: largest bundle zip accepted by POST /bundles, and its largest uncompressed size
    max_bundle_bytes: int = 512 * MB
    max_bundle_uncompressed_bytes: int = 2048 * MB
    #: the request head must arrive within this long (slow-loris guard, backend/http_limits.py)
    header_timeout_s: float = 10.0
    #: each body chunk within this long; the whole body at this rate or faster
    body_idle_timeout_s: float = 10.0
    body_min_rate_bps: float = 256 * 1024
    #: large request bodies (> 1 MB) in flight at once (one more: 503); bundle imports: 1
    max_concurrent_uploads: int = 2
    #: large request bodies per client: this many per second after a burst (one more: 429,
    #: backend/upload_rate.py); 0: no limit
    upload_rate_per_s: float = 2.0
    upload_burst: int = 10
    #: share of wall time one client's bundle imports may take the server, after a first
    #: ``import_burst_s`` (one more: 429 ``import_rate_limited``, backend/upload_rate.py); 0: off
    import_share: float = 0.2
    import_burst_s: float = 30.0
    #: reverse proxies / PLC gateways whose forwarding header names the client of those
    #: buckets (addresses or CIDR networks; a string: comma-separated); empty: the client is
    #: the TCP peer (backend/trusted_proxies.py)
    trusted_proxies: tuple[str, ...] = ()
    #: the one forwarding header believed from them: "x-forwarded-for" or "forwarded"
    proxy_header: str = "x-forwarded-for"
    #: largest number of points in one /transform call
    max_transform_points: int = 100_000
    #: browser origins allowed by CORS (empty = CORS closed)
    cors_origins: tuple[str, ...] = ()
    #: the simulated rig's seed (source "sim")
    sim_seed: int = 0
    #: immediate checks
    min_move_mm: float = 10.0
    max_axis_deviation_deg: float = 10.0
    min_valid_fraction: float = 0.5
    edge_margin_px: float = 12.0
    #: verification touches this close to the calibration ones: "the board did not move"
    board_moved_min_mm: float = 2.0
    #: sessions need an operator and accepting needs who accepts (the wizard asks for both);
    #: on by default (traceability), off with --no-require-operator / GANTRYCAL_REQUIRE_OPERATOR=0
    require_operator: bool = True
    #: PLC-driven plan (backend/plc_plan.py): arrival = pushed TCP within this many mm of the
    #: target, still there this many seconds later
    plc_tolerance_mm: float = 0.5
    plc_settle_s: float = 0.5
    #: station analysis runs in a worker process killed after this long (None: in-thread)
    analysis_timeout_s: float | None = 5.0
    #: reading one upload (a station's multipart + files, a bundle zip) in a worker process
    #: (backend/upload_parsing.py): stopped past this; None: in the request's thread
    upload_parse_timeout_s: float | None = 60.0
    #: start the 3D viewer (backend/viewer.py) if that module exists
    viewer: bool = True
    viewer_port: int = 8080
    #: also serve OPC UA on this opc.tcp:// address (backend/opcua/, docs/plc.md); None: off
    opcua_url: str | None = None
    log_level: str = "info"
    #: ``postgresql://user:pass@host/db``: the plant's registry (None: SQLite in data_dir)
    store: str | None = None
    #: this server's name in the registry's records and audit (e.g. "cell-3")
    cell_id: str | None = None
    #: the database unreachable at start-up: run on data_dir's SQLite (said in /health)
    store_fallback: bool = False
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "data_dir", Path(self.data_dir))
        if self.folder is not None:
            object.__setattr__(self, "folder", Path(self.folder))
        if self.source not in SOURCES:
            raise InvalidValueError(message_code="err_setting_source",
                                    params={"sources": list(SOURCES), "source": repr(self.source)},
                                    field="source")
        if self.source == "folder" and self.folder is None:
            raise InvalidValueError(message_code="err_setting_folder", field="folder")
        if not 0 <= int(self.port) <= 65535:
            raise InvalidValueError(message_code="err_setting_port",
                                    params={"port": str(self.port)}, field="port")
        if self.proxy_header not in PROXY_HEADERS:
            raise InvalidValueError(message_code="err_setting_proxy_header", field="proxy_header",
                                    params={"choices": ", ".join(PROXY_HEADERS),
                                            "value": repr(self.proxy_header)[:80]})
        # canonical networks ("10.0.0.5/32"), refused with the entry named (exit 2 at start)
        object.__setattr__(self, "trusted_proxies",
                           tuple(str(n) for n in parse_trusted(self.trusted_proxies)))
        for name, (lo, hi) in _RANGES.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not lo <= v <= hi:
                raise InvalidValueError(message_code="err_setting_range", field=name, params={
                    "name": name, "lo": f"{lo:g}", "hi": f"{hi:g}", "value": repr(v)})

    @classmethod
    def from_env(cls, **overrides) -> Settings:
        """Defaults, then ``GANTRYCAL_*`` environment variables, then ``overrides``."""
        env: dict = {}
        if os.environ.get("GANTRYCAL_TOKEN"):
            env["token"] = os.environ["GANTRYCAL_TOKEN"]
        if os.environ.get("GANTRYCAL_DATA_DIR"):
            env["data_dir"] = Path(os.environ["GANTRYCAL_DATA_DIR"])
        if os.environ.get("GANTRYCAL_SOURCE"):
            env["source"] = os.environ["GANTRYCAL_SOURCE"]
        if os.environ.get("GANTRYCAL_FOLDER"):
            env["folder"] = Path(os.environ["GANTRYCAL_FOLDER"])
        if os.environ.get("GANTRYCAL_STORE"):
            env["store"] = os.environ["GANTRYCAL_STORE"]
        if os.environ.get("GANTRYCAL_CELL_ID"):
            env["cell_id"] = os.environ["GANTRYCAL_CELL_ID"]
        if os.environ.get("GANTRYCAL_TRUSTED_PROXIES"):
            env["trusted_proxies"] = os.environ["GANTRYCAL_TRUSTED_PROXIES"]
        if os.environ.get("GANTRYCAL_PROXY_HEADER"):
            env["proxy_header"] = os.environ["GANTRYCAL_PROXY_HEADER"].strip().lower()
        if os.environ.get("GANTRYCAL_REQUIRE_OPERATOR"):
            env["require_operator"] = env_flag("GANTRYCAL_REQUIRE_OPERATOR", True)
        env.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**env)

    def with_(self, **changes) -> Settings:
        return replace(self, **changes)

    @property
    def is_loopback(self) -> bool:
        return is_loopback_host(self.host)

    @property
    def url(self) -> str:
        host = self.host if ":" not in self.host else f"[{self.host}]"
        return f"http://{host}:{self.port}"


def env_flag(name: str, default: bool) -> bool:
    """An on/off environment variable: ``0``, ``false``, ``no``, ``off`` are off."""
    value = os.environ.get(name, "").strip().lower()
    if not value:
        return default
    return value not in ("0", "false", "no", "off")


def is_loopback_host(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and 'localhost'; False for 0.0.0.0 and real interfaces."""
    if host in ("localhost", "localhost.localdomain"):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
