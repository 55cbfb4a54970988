"""The per-client token bucket for large uploads (backend/upload_rate.py)."""

from __future__ import annotations

import pytest

from backend.upload_rate import MAX_CLIENTS, UploadRate
from calib_core.formats.bundle import bundle_to_zip_bytes
from calib_core.simulate import simulate_session
from tests.backend.conftest import API, make_client, new_session


@pytest.fixture(scope="module")
def sim_bundle() -> bytes:
    session, _ = simulate_session(3)
    return bundle_to_zip_bytes(session)


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_bucket_gives_a_burst_then_the_rate_per_client():
    clock = Clock()
    rate = UploadRate(None, rate_per_s=2.0, burst=3, clock=clock)
    assert [rate.take("a") for _ in range(3)] == [0.0, 0.0, 0.0]
    assert rate.take("a") == 0.5  # one token comes back in 1 / 2 s
    assert rate.take("b") == 0.0  # another client has its own bucket
    clock.t += 0.5
    assert rate.take("a") == 0.0 and rate.take("a") == 0.5
    clock.t += 60  # refills up to the burst, not beyond
    assert [rate.take("a") for _ in range(4)][-1] == 0.5


def test_bucket_table_stays_bounded():
    clock = Clock()
    rate = UploadRate(None, rate_per_s=1.0, burst=1, clock=clock)
    for i in range(MAX_CLIENTS + 10):
        rate.take(f"10.0.{i // 256}.{i % 256}")
        clock.t += 0.001
    assert len(rate.buckets) <= MAX_CLIENTS


def test_large_uploads_past_the_rate_are_429_small_requests_never(tmp_path):
    with make_client(tmp_path, source="upload", upload_rate_per_s=0.01, upload_burst=2) as c:
        big = b"x" * 1_100_000
        headers = {"content-type": "multipart/form-data; boundary=b"}
        for _ in range(2):  # the burst: refused by the route (no such session), not the bucket
            r = c.put(f"{API}/sessions/nope/stations/P0", content=big, headers=headers)
            assert r.status_code == 404, r.text
        r = c.post(f"{API}/bundles", content=big, headers={"content-type": "application/zip"})
        assert r.status_code == 429, r.text
        body = r.json()
        assert body["code"] == "upload_rate_limited" and body["message_code"] == "err_upload_rate"
        # one token per 100 s, less what came back while the burst was sent (a loaded
        # machine: seconds)
        wait_s = body["retry_after_s"]
        assert r.headers["retry-after"] == str(wait_s) and 80 <= wait_s <= 100
        assert r.headers["connection"] == "close" and f"wait {wait_s} s" in body["hint"]
        assert body["hint_items"][0]["code"] == "hint_upload_rate"
        for _ in range(5):  # small bodies are not counted
            assert new_session(c)["id"]


def test_import_time_bucket_gives_a_burst_then_a_share_of_the_time():
    """Bundle imports draw on a bucket of seconds: 5 s at once, then 0.2 s per second."""
    clock = Clock()
    rate = UploadRate(None, import_share=0.2, import_burst_s=5.0, clock=clock)
    assert rate.import_wait("a") == 0.0
    rate.charge_import("a", 6.0)  # a long import may overdraw the bucket (by 1 s)...
    wait = rate.import_wait("a")
    assert 5.0 <= wait <= 6.0  # ...which refills at 0.2 s/s: 5 s, plus half a second margin
    assert rate.import_wait("b") == 0.0  # per client
    clock.t += wait
    assert rate.import_wait("a") == 0.0
    clock.t += 3600  # refills to the burst, not beyond
    rate.charge_import("a", 5.0)
    assert rate.import_wait("a") > 0


def test_a_client_importing_all_the_time_gets_429_import_rate_limited(tmp_path, sim_bundle):
    """After its import-time burst a client's next bundle is refused at the headers, with a
    sentence, a Retry-After, and the session list unchanged; another client is not."""
    with make_client(tmp_path, source="upload", import_share=0.01, import_burst_s=0.001) as c:
        r = c.post(f"{API}/bundles", content=sim_bundle,
                   headers={"content-type": "application/zip"})
        assert r.status_code in (200, 201), r.text[:300]
        n = len(c.get(f"{API}/sessions").json())
        r = c.post(f"{API}/bundles", content=sim_bundle,
                   headers={"content-type": "application/zip"})
        assert r.status_code == 429, r.text[:300]
        body = r.json()
        assert body["code"] == "import_rate_limited" and body["message_code"] == "err_import_rate"
        assert int(r.headers["retry-after"]) >= 1 and r.headers["connection"] == "close"
        assert "1 %" in body["message"] and body["hint_items"][0]["code"] == "hint_upload_rate"
        assert len(c.get(f"{API}/sessions").json()) == n


@pytest.mark.parametrize("field,value", [
    ("import_share", float("nan")), ("import_share", 1.5), ("upload_rate_per_s", -1.0),
    ("upload_burst", True), ("header_timeout_s", float("inf")), ("max_concurrent_uploads", 0)])
def test_server_limits_out_of_range_are_refused_with_the_setting_named(tmp_path, field, value):
    from backend.config import Settings
    from calib_core.errors import InvalidValueError

    with pytest.raises(InvalidValueError) as e:
        Settings(data_dir=tmp_path, **{field: value})
    assert e.value.message_code == "err_setting_range" and field in str(e.value)
