"""The per-client buckets behind a trusted reverse proxy or PLC gateway
(backend/trusted_proxies.py, backend/upload_rate.py, ``serve --trusted-proxy``)."""

from __future__ import annotations

import asyncio
import socket

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend.config import Settings
from backend.trusted_proxies import (
    MAX_HEADER_BYTES,
    TrustedProxies,
    parse_address,
    parse_trusted,
    peer_key,
)
from backend.upload_rate import UploadRate
from benchmarks._live import API, Server
from calib_core.errors import InvalidValueError
from cli.main import main

XFF = b"x-forwarded-for"
PROXIES = TrustedProxies(parse_trusted("10.0.0.5, 10.0.1.0/24, fd00::/64"))


def key(peer, *values: str | bytes, proxies=PROXIES, name=XFF) -> str:
    return proxies.client_key(peer, [(name, v if isinstance(v, bytes) else v.encode())
                                     for v in values])


@pytest.mark.parametrize("peer,values,expected", [
    ("10.0.0.5", ["203.0.113.7"], "203.0.113.7"),  # behind the proxy
    ("10.0.0.5", ["1.1.1.1, 203.0.113.7"], "203.0.113.7"),  # the client's own entry ignored
    ("10.0.0.5", ["1.1.1.1", "203.0.113.7"], "203.0.113.7"),  # two header lines, in order
    ("10.0.0.5", ["1.1.1.1, 203.0.113.7, 10.0.1.9"], "203.0.113.7"),  # two trusted hops
    ("10.0.0.5", ["10.0.1.8, 10.0.1.9"], "10.0.1.8"),  # all trusted: the farthest
    ("10.0.0.9", ["203.0.113.7"], "10.0.0.9"),  # an untrusted peer: its header ignored
    ("10.0.0.5", [], "10.0.0.5"),  # no header: the proxy itself
    ("10.0.0.5", [""], "10.0.0.5"),  # empty
    ("10.0.0.5", ["garbage"], "10.0.0.5"),  # the proxy's bucket, never a picked key
    ("10.0.0.5", ["203.0.113.7, unknown"], "10.0.0.5"),
    ("10.0.0.5", ["203.0.113.7:5555"], "203.0.113.7"),  # ports dropped
    ("10.0.0.5", ["[2001:db8::1]:443"], "2001:db8::1"),
    ("10.0.0.5", ["[2001:db8::1]"], "2001:db8::1"),
    ("10.0.0.5", ["2001:DB8:0::1"], "2001:db8::1"),  # canonical form
    ("10.0.0.5", ["[2001:db8::1"], "10.0.0.5"),  # unclosed bracket
    ("10.0.0.5", ["[2001:db8::1]:x"], "10.0.0.5"),
    ("10.0.0.5", ["203.0.113.7:99999999"], "10.0.0.5"),
    ("::ffff:10.0.0.5", ["203.0.113.7"], "203.0.113.7"),  # a dual-stack socket's peer
    ("fd00::2", ["::ffff:203.0.113.7"], "203.0.113.7"),
    ("fe80::1%eth0", ["203.0.113.7"], "fe80::1%eth0"),
    (None, ["203.0.113.7"], "?"),
    ("testclient", ["203.0.113.7"], "testclient"),
])
def test_the_client_is_the_right_most_untrusted_entry_of_a_trusted_peer(peer, values, expected):
    assert key(peer, *values) == expected


def test_forwarded_header_mode_reads_for_and_only_that_header():
    fwd = TrustedProxies(parse_trusted(["10.0.0.5"]), "forwarded")
    name = b"forwarded"
    assert key("10.0.0.5", 'for=1.1.1.1, For="[2001:db8:cafe::17]:4711";proto=https',
               proxies=fwd, name=name) == "2001:db8:cafe::17"
    assert key("10.0.0.5", "for=192.0.2.60;proto=http;by=203.0.113.43", proxies=fwd,
               name=name) == "192.0.2.60"
    for junk in ("for=unknown", "for=_hidden", "proto=http", "for=1.2.3.4;for=5.6.7.8", ""):
        assert key("10.0.0.5", junk, proxies=fwd, name=name) == "10.0.0.5", junk
    # the header not chosen is not read: nginx passes a client's own Forwarded on untouched
    assert key("10.0.0.5", "203.0.113.7", proxies=fwd) == "10.0.0.5"
    assert key("10.0.0.5", "for=203.0.113.7", name=name) == "10.0.0.5"


def test_header_work_is_capped():
    """10 000 entries, a megabyte: only the tail is read, whole entries only."""
    huge = ", ".join(["198.51.100.1"] * 10_000)
    assert key("10.0.0.5", huge) == "198.51.100.1"
    assert key("10.0.0.5", "x" * 1_000_000 + ", 198.51.100.2") == "198.51.100.2"
    # a tail that would cut an address in half ("…2001:db8::1" → "b8::1") drops that entry
    cut = "2001:db8::1" + ", 10.0.1.9" * 500
    assert len(cut) > MAX_HEADER_BYTES and key("10.0.0.5", cut) == "10.0.1.9"
    # more trusted hops than the walk looks at: the last trusted one, never the left end
    assert key("10.0.0.5", "203.0.113.7, " + ", ".join(["10.0.1.9"] * 100)) == "10.0.1.9"


ADDRESSES = st.one_of(st.ip_addresses().map(str),
                      st.ip_addresses(v=6).map(lambda a: f"[{a}]:{a.packed[0]}"))
ENTRY = st.one_of(ADDRESSES, st.text(max_size=30),
                  st.sampled_from(["10.0.0.5", "10.0.1.3", "fd00::9", "unknown", "for=",
                                   '"', "[", "]:", ";", "", " "]))
HEADER = st.one_of(st.lists(ENTRY, max_size=40).map(", ".join).map(str.encode),
                   st.binary(max_size=600))
NAMES = st.sampled_from([XFF, b"forwarded", b"X-Forwarded-For", b"host"])
HEADERS = st.lists(st.tuples(NAMES, HEADER), max_size=6)
PEERS = st.one_of(ADDRESSES, st.text(max_size=20), st.none(),
                  st.sampled_from(["10.0.0.5", "10.0.1.77", "fd00::1", "::ffff:10.0.0.5"]))


@settings(max_examples=150, deadline=None)
@given(peer=PEERS, headers=HEADERS, mode=st.sampled_from(["x-forwarded-for", "forwarded"]))
def test_any_header_never_raises_and_an_untrusted_peer_is_keyed_by_itself(peer, headers, mode):
    proxies = TrustedProxies(parse_trusted("10.0.0.5, 10.0.1.0/24, fd00::/64"), mode)
    got = proxies.client_key(peer, headers)
    ip = parse_address(peer or "")
    if ip is None or not proxies.trusts(ip):
        assert got == peer_key(peer)
    else:
        assert parse_address(got) is not None  # an address: the peer's or a forwarded one


@settings(max_examples=200, deadline=None)
@given(forged=HEADER, client=st.ip_addresses(), hops=st.lists(
    st.sampled_from(["10.0.0.5", "10.0.1.3", "fd00::9"]), max_size=3),
    mode=st.sampled_from(["x-forwarded-for", "forwarded"]))
def test_whatever_the_client_forged_the_proxys_entry_wins(forged, client, hops, mode):
    """A client behind the proxy writes any header it likes; the proxy appends what it saw:
    that address is the key (unless it is a trusted one itself)."""
    proxies = TrustedProxies(parse_trusted("10.0.0.5, 10.0.1.0/24, fd00::/64"), mode)
    ip = parse_address(str(client))
    if proxies.trusts(ip):
        return
    entries = [str(client), *hops]
    if mode == "forwarded":
        entries = [f'for="[{e}]"' if ":" in e else f"for={e}" for e in entries]
    name = mode.encode()
    headers = [(name, forged), (name, ", ".join(entries).encode())]
    assert proxies.client_key("10.0.0.5", headers) == str(ip)


@pytest.mark.parametrize("value,code", [
    (("nginx",), "err_setting_proxy"), (("10.0.0.0/33",), "err_setting_proxy"),
    (("[::1]",), "err_setting_proxy"), (("",), "err_setting_proxy"), ((5,), "err_setting_proxy"),
    (("10.0.0.5/24",), "err_setting_proxy_host_bits"), (("::/0",), "err_setting_proxy_everyone"),
    (("0.0.0.0/0",), "err_setting_proxy_everyone"),
    (tuple(f"10.0.{i // 256}.{i % 256}" for i in range(300)), "err_setting_proxy_count")])
def test_a_bad_trusted_proxy_setting_is_refused_with_its_entry(tmp_path, value, code):
    with pytest.raises(InvalidValueError) as e:
        Settings(data_dir=tmp_path, trusted_proxies=value)
    assert e.value.message_code == code and e.value.fields["field"] == "trusted_proxies"
    assert e.value.fields["hint_items"][0]["code"] == "hint_setting_proxy"
    if code == "err_setting_proxy_host_bits":
        assert "10.0.0.0/24" in e.value.message


def test_the_setting_from_the_environment_in_canonical_form(tmp_path, monkeypatch):
    monkeypatch.setenv("GANTRYCAL_TRUSTED_PROXIES", "10.0.0.5, fd00::/64 ::ffff:10.1.0.0/112")
    monkeypatch.setenv("GANTRYCAL_PROXY_HEADER", "Forwarded")
    s = Settings.from_env(data_dir=tmp_path)
    assert s.trusted_proxies == ("10.0.0.5/32", "fd00::/64", "10.1.0.0/16")
    assert s.proxy_header == "forwarded"
    assert Settings(data_dir=tmp_path).trusted_proxies == ()  # default: nobody is trusted


def test_serve_refuses_a_bad_trusted_proxy_or_header_with_exit_2(tmp_path, capsys, monkeypatch):
    base = ["serve", "--port", "0", "--data-dir", str(tmp_path), "--no-viewer"]
    assert main([*base, "--trusted-proxy", "10.0.0.5", "--trusted-proxy", "proxy.lan"]) == 2
    err = capsys.readouterr().err
    assert "'proxy.lan' (entry 2" in err and "--trusted-proxy 10.0.0.5" in err
    monkeypatch.setenv("GANTRYCAL_PROXY_HEADER", "x-real-ip")
    assert main(base) == 2
    assert "proxy_header must be one of x-forwarded-for, forwarded" in capsys.readouterr().err


class _Routes:
    """The app behind the buckets: answers 404 without reading the body, counts calls."""

    def __init__(self) -> None:
        self.calls = 0

    async def __call__(self, scope, receive, send):
        self.calls += 1
        await send({"type": "http.response.start", "status": 404, "headers": []})
        await send({"type": "http.response.body", "body": b""})


def _status(rate: UploadRate, peer: str, **headers: str) -> int:
    """One large upload through ``rate`` (ASGI) from ``peer``: the status answered."""
    out: list[dict] = []
    scope = {"type": "http", "method": "PUT", "path": f"{API}/sessions/s/stations/P0",
             "client": (peer, 40000), "headers": [
                 (b"content-length", b"2000000"),
                 *((k.replace("_", "-").encode(), v.encode()) for k, v in headers.items())]}

    async def send(message):
        out.append(message)

    async def receive():
        return {"type": "http.request", "body": b"", "more_body": False}

    asyncio.run(rate(scope, receive, send))
    return out[0]["status"]


@pytest.mark.parametrize("mode,header", [("x-forwarded-for", "x_forwarded_for"),
                                         ("forwarded", "forwarded")])
def test_asgi_two_clients_behind_a_proxy_get_two_buckets_a_forger_one(mode, header):
    """Burst 1: each client's second large upload is 429. Behind the trusted proxy A and B
    have their own bucket; an untrusted peer changing its forged header each time has one."""
    routes = _Routes()
    rate = UploadRate(routes, rate_per_s=0.001, burst=1,
                      trusted=TrustedProxies(parse_trusted(["10.0.0.5"]), mode))

    def via_proxy(addr: str) -> int:
        value = f"for={addr}" if mode == "forwarded" else addr
        return _status(rate, "10.0.0.5", **{header: value})

    assert [via_proxy("203.0.113.1"), via_proxy("203.0.113.2")] == [404, 404]
    assert [via_proxy("203.0.113.1"), via_proxy("203.0.113.2")] == [429, 429]
    assert via_proxy("203.0.113.3") == 404  # a third client, still its own
    assert _status(rate, "10.0.0.5") == 404  # the proxy itself (no header): its own bucket
    forged = [_status(rate, "198.51.100.9", **{header: f"203.0.113.{i}"}) for i in range(10, 14)]
    assert forged == [404, 429, 429, 429]
    assert routes.calls == 5


def _put_status(port: int, source: str, xff: str | None) -> int:
    """The status of a large station upload's headers sent from ``source`` (a loopback
    address), answered before any body byte (404 unknown session, or 429)."""
    with socket.socket() as s:
        s.settimeout(20)
        s.bind((source, 0))
        s.connect(("127.0.0.1", port))
        head = (f"PUT {API}/sessions/nope/stations/P0 HTTP/1.1\r\nHost: x\r\n"
                "Content-Type: multipart/form-data; boundary=b\r\nContent-Length: 2000000\r\n")
        if xff is not None:
            head += f"X-Forwarded-For: {xff}\r\n"
        s.sendall((head + "\r\n").encode())
        line = b""
        while b"\r\n" not in line:
            chunk = s.recv(4096)
            if not chunk:
                break
            line += chunk
    return int(line.split(b" ", 2)[1])


@pytest.mark.slow
def test_live_server_behind_a_trusted_proxy(tmp_path):
    """``gantrycal serve --trusted-proxy 127.0.0.2``: the proxy's clients have their own
    buckets (10 large uploads at once each); 127.0.0.1, not trusted — though uvicorn on its
    own would believe it — gets one bucket whatever X-Forwarded-For it forges."""
    with Server(tmp_path, "--source", "upload", "--upload-rate", "0.001",
                "--trusted-proxy", "127.0.0.2") as server:
        forger = [_put_status(server.port, "127.0.0.1", f"203.0.113.{i}") for i in range(11)]
        assert forger == [404] * 10 + [429]
        for client in ("198.51.100.1", "198.51.100.2"):
            got = [_put_status(server.port, "127.0.0.2", f"6.6.6.6, {client}")
                   for _ in range(11)]
            assert got == [404] * 10 + [429], client
        assert _put_status(server.port, "127.0.0.2", None) == 404  # the proxy's own
