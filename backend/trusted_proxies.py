"""Who a request's client is behind a trusted reverse proxy or PLC gateway: the key of the
per-client buckets (backend/upload_rate.py).

A proxy or gateway connects on behalf of its clients, so all of them reach the server from the
proxy's address. The server believes a forwarding header only from the direct peers listed in
``Settings.trusted_proxies`` (``gantrycal serve --trusted-proxy ADDR_OR_CIDR``), and only the
one header ``Settings.proxy_header`` names (:data:`HEADERS`: ``X-Forwarded-For``, the default,
or the standard ``Forwarded: for=``): nginx's ``$proxy_add_x_forwarded_for`` appends to
X-Forwarded-For but passes a client's own ``Forwarded`` on untouched, so believing both would
let a client choose. The client is then the right-most address of the chain that is not itself
trusted — the one the last trusted proxy saw; what stands to its left was written by the
client and is ignored. With no proxy trusted, or a peer that is not, the key is the peer's
address and no header is read.

Bounded work: at most the last :data:`MAX_HEADER_BYTES` of the header (whole entries only) and
its last :data:`MAX_HOPS` entries are looked at. An entry where the walk stops that is not an
address (garbage, empty, ``unknown``, an obfuscated ``_name``, longer than
:data:`MAX_ENTRY_CHARS`) gives the last trusted address — the proxy's bucket, as without the
setting — never a key the client picked. Nothing here raises on a header.
"""

from __future__ import annotations

import ipaddress
import re
from collections.abc import Iterable
from ipaddress import IPv4Address, IPv4Network, IPv6Address, IPv6Network

from calib_core.errors import InvalidValueError

Address = IPv4Address | IPv6Address
Network = IPv4Network | IPv6Network

#: the forwarding headers a server may be told to believe (``Settings.proxy_header``)
HEADERS: tuple[str, ...] = ("x-forwarded-for", "forwarded")
#: the header's tail looked at, bytes (16 IPv6 addresses with zones and ports fit many times)
MAX_HEADER_BYTES = 4096
#: entries of the chain looked at, from the right (trusted proxies in a row; real chains: 1–3)
MAX_HOPS = 16
#: longest entry read as an address: ``"[v6 with a zone]:port"``
MAX_ENTRY_CHARS = 80
#: most entries ``trusted_proxies`` may list (a plant gives its proxies' subnets beyond that)
MAX_TRUSTED = 256

_PORT = re.compile(r"[0-9]{1,5}")
_MAPPED = IPv6Network("::ffff:0:0/96")
#: where a refusal of the setting points, and what to do
_FIELD = {"field": "trusted_proxies", "hint_code": "hint_setting_proxy"}


def _shown(value) -> str:
    """A setting's value as a message shows it: its repr, at most 80 characters."""
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def parse_trusted(entries: str | Iterable[str]) -> tuple[Network, ...]:
    """The networks of the ``trusted_proxies`` setting: addresses (one host) and CIDR networks,
    IPv4 or IPv6; a string is split at commas and blanks (``GANTRYCAL_TRUSTED_PROXIES``).

    Raises
    ------
    InvalidValueError
        An entry that is not an address or a network (host names are not looked up), a network
        with host bits set, one covering every address (``/0``), more than :data:`MAX_TRUSTED`.
    """
    if isinstance(entries, str):
        entries = [e for e in re.split(r"[\s,]+", entries) if e]
    entries = list(entries)
    if len(entries) > MAX_TRUSTED:
        raise InvalidValueError(message_code="err_setting_proxy_count", params={
            "max": str(MAX_TRUSTED), "count": str(len(entries))}, **_FIELD)
    out: list[Network] = []
    for index, entry in enumerate(entries, 1):
        text = entry.strip() if isinstance(entry, str) else None
        try:
            net = ipaddress.ip_network(text, strict=True) if text else None
        except ValueError:
            try:
                loose = ipaddress.ip_network(text, strict=False)
            except ValueError:
                net = None
            else:
                raise InvalidValueError(message_code="err_setting_proxy_host_bits", params={
                    "value": _shown(entry), "index": str(index), "network": str(loose)},
                    **_FIELD) from None
        if net is None:
            raise InvalidValueError(message_code="err_setting_proxy", params={
                "value": _shown(entry), "index": str(index)}, **_FIELD)
        if net.prefixlen == 0:
            raise InvalidValueError(message_code="err_setting_proxy_everyone", params={
                "value": _shown(entry), "index": str(index)}, **_FIELD)
        if isinstance(net, IPv6Network) and net.prefixlen >= 96 and net.subnet_of(_MAPPED):
            # peers are compared as IPv4 (parse_address): ::ffff:10.0.0.5 is 10.0.0.5
            net = IPv4Network((int(net.network_address) & 0xFFFFFFFF, net.prefixlen - 96))
        out.append(net)
    return tuple(out)


def parse_address(text: str) -> Address | None:
    """An address as a peer or a forwarding header writes it — ``192.0.2.7``,
    ``192.0.2.7:443``, ``2001:db8::1``, ``[2001:db8::1]``, ``[2001:db8::1]:443``, each
    optionally in double quotes (``Forwarded``) — without its port; an IPv4-mapped IPv6
    address as its IPv4. None for anything else (never raises)."""
    s = text.strip()
    if len(s) > MAX_ENTRY_CHARS:
        return None
    if len(s) >= 2 and s[0] == s[-1] == '"':
        s = s[1:-1].strip()
    if s.startswith("["):
        end = s.find("]")
        port = s[end + 1:]
        if end < 0 or (port and not (port[0] == ":" and _PORT.fullmatch(port[1:]))):
            return None
        s = s[1:end]
    elif s.count(":") == 1:  # IPv4 with a port (a bare IPv6 has two colons or more)
        s, _, port = s.partition(":")
        if not _PORT.fullmatch(port):
            return None
    try:
        ip = ipaddress.ip_address(s)
    except ValueError:
        return None
    if isinstance(ip, IPv6Address) and ip.ipv4_mapped is not None:
        return ip.ipv4_mapped
    return ip


def _forwarded_for(element: str) -> str:
    """The ``for=`` value of one ``Forwarded`` element ("" if it has none, or two)."""
    values = [v for k, _, v in (p.partition("=") for p in element.split(";"))
              if k.strip().lower() == "for"]
    return values[0] if len(values) == 1 else ""


class TrustedProxies:
    """The trusted set of a server and the client key of a request (module docstring)."""

    def __init__(self, networks: Iterable[Network] = (),
                 header: str = "x-forwarded-for") -> None:
        networks = tuple(networks)
        self._v4 = tuple(n for n in networks if n.version == 4)
        self._v6 = tuple(n for n in networks if n.version == 6)
        self.header = header
        self._name = header.encode("latin-1")

    @classmethod
    def of(cls, settings) -> TrustedProxies:
        """Those of a :class:`~backend.config.Settings`."""
        return cls(parse_trusted(settings.trusted_proxies), settings.proxy_header)

    def __bool__(self) -> bool:
        return bool(self._v4 or self._v6)

    def trusts(self, ip: Address) -> bool:
        return any(ip in n for n in (self._v4 if ip.version == 4 else self._v6))

    def _chain(self, headers: Iterable[tuple[bytes, bytes]]) -> list[str]:
        """The header's last entries, right-most first: at most :data:`MAX_HEADER_BYTES` of its
        lines (joined in order, as one header) and :data:`MAX_HOPS` whole entries."""
        lines: list[bytes] = []
        size = 0
        for name, value in reversed(list(headers)):
            if name.lower() == self._name:
                lines.append(value)
                size += len(value) + 1
                if size > MAX_HEADER_BYTES:
                    break
        text = b",".join(reversed(lines))
        if len(text) > MAX_HEADER_BYTES:  # the tail, from its first whole entry on
            text = text[-MAX_HEADER_BYTES:]
            text = text[text.find(b",") + 1:] if b"," in text else b""
        entries = text.decode("latin-1").split(",")[-MAX_HOPS:]
        entries.reverse()
        return entries

    def client_key(self, peer: str | None, headers: Iterable[tuple[bytes, bytes]]) -> str:
        """The bucket key of a request from ``peer`` (the TCP peer's host) with ``headers``
        (the ASGI scope's): the peer's address unless the peer is trusted, then the
        right-most untrusted address of the forwarding chain (module docstring)."""
        own = peer_key(peer)
        if not (self._v4 or self._v6):
            return own
        last = parse_address(peer or "")
        if last is None or not self.trusts(last):
            return own
        forwarded = self.header == "forwarded"
        for entry in self._chain(headers):
            ip = parse_address(_forwarded_for(entry) if forwarded else entry)
            if ip is None:
                break
            if not self.trusts(ip):
                return str(ip)
            last = ip
        return str(last)


def peer_key(peer: str | None) -> str:
    """A peer's own key: its address in canonical form (IPv4-mapped IPv6 as IPv4), or the host
    string itself when it is not an address (a Unix socket: ``"?"`` when there is none)."""
    if not peer:
        return "?"
    ip = parse_address(peer)
    return peer if ip is None else str(ip)
