"""calib_core.values: Point3 and Cloud are checked once where they enter and trusted after.

The counting tests wrap the one validator of each type and walk a touch and a cloud from where
they enter (a bundle read by the core and by the CLI) to the solved calibration.
"""

from __future__ import annotations

import pickle
from collections import Counter

import numpy as np
import pytest

from calib_core import values
from calib_core.errors import InvalidInputError
from calib_core.session import Station
from calib_core.simulate import RigConfig, simulate_session
from calib_core.values import Cloud, Point3, check_cloud, check_point3


def test_a_checked_point_is_read_only_and_returned_as_it_is():
    p = check_point3([1, 2.5, 3], name="touch A")
    assert isinstance(p, Point3) and Point3.trusted(p) and p.tolist() == [1.0, 2.5, 3.0]
    assert check_point3(p, name="other") is p
    with pytest.raises(ValueError, match="read-only"):
        p[0] = 7.0


def test_anything_derived_from_a_checked_value_is_checked_again():
    p = check_point3([1, 2, 3], name="p")
    for derived in (p + 1.0, p[:2], p.copy(), p.reshape(3), np.asarray(p)):
        assert not Point3.trusted(derived)
    c = check_cloud(np.full((4, 5, 3), 500.0, np.float32))
    assert Cloud.trusted(c) and not Cloud.trusted(c * 1.001) and not Cloud.trusted(c[..., 2])
    with pytest.raises(InvalidInputError, match="must be an organized cloud"):
        check_cloud(c[..., 2])  # a slice is a plain array: its shape is checked


def test_checked_values_survive_the_pipe_to_the_analysis_worker():
    c = check_cloud(np.full((4, 5, 3), 500.0, np.float32))
    back = pickle.loads(pickle.dumps(c))
    assert Cloud.trusted(back) and np.array_equal(back, c) and not back.flags.writeable
    assert not Cloud.trusted(pickle.loads(pickle.dumps(c.copy())))


def test_restore_trusts_the_store_and_check_does_not():
    assert Point3.trusted(Point3.restore([1.0, 2.0, 3.0]))
    with pytest.raises(InvalidInputError, match="within ±1,000,000 mm"):
        check_point3(np.array([2e6, 0.0, 0.0]), name="tcp")


@pytest.fixture(scope="module")
def small_bundle(tmp_path_factory):
    from calib_core.formats import write_bundle

    cfg = RigConfig(width=364, height=272, fx=700.0, fy=700.0)
    session, _ = simulate_session(5, config=cfg)
    return session, str(write_bundle(session, tmp_path_factory.mktemp("b") / "bundle"))


@pytest.fixture
def counted(monkeypatch):
    """Counts of the one point and the one cloud validation, by value name."""
    calls: Counter = Counter()
    real_p, real_c = values._validate_point3, values._validate_cloud

    def point(value, name, label):
        calls["point", name] += 1
        return real_p(value, name, label)

    def cloud(c, name, label):
        calls["cloud", name] += 1
        return real_c(c, name, label)

    monkeypatch.setattr(values, "_validate_point3", point)
    monkeypatch.setattr(values, "_validate_cloud", cloud)
    return calls


def _expect_once(calls: Counter, session) -> None:
    n_touch = len(session.touches) + len(session.verification_touches)
    n_station = len(session.stations) + len(session.verification_stations)
    points = {k: v for k, v in calls.items() if k[0] == "point"}
    clouds = {k: v for k, v in calls.items() if k[0] == "cloud"}
    assert len(points) == n_touch + n_station and set(points.values()) == {1}, calls
    assert len(clouds) == n_station and set(clouds.values()) == {1}, calls


def test_a_bundle_read_by_the_core_validates_each_touch_and_cloud_once(small_bundle, counted):
    from calib_core.formats import read_bundle
    from calib_core.pipeline import calibrate

    session, path = small_bundle
    read = read_bundle(path)
    assert all(Cloud.trusted(s.cloud) and Point3.trusted(s.tcp) for s in read.stations)
    assert all(Point3.trusted(t.base) for t in read.touches)
    calibrate(read)
    _expect_once(counted, session)


def test_the_cli_solve_validates_each_touch_and_cloud_once(small_bundle, counted, capsys):
    from cli.main import main

    session, path = small_bundle
    assert main(["solve", path, "--json", "--correct-sensor-scale"]) == 0
    capsys.readouterr()
    _expect_once(counted, session)


def test_a_station_takes_checked_values_as_they_are(counted):
    tcp = check_point3([1, 2, 3], name="tcp")
    cloud = check_cloud(np.full((4, 5, 3), 500.0, np.float32))
    s = Station("P0", tcp, cloud)
    assert s.tcp is tcp and s.cloud is cloud
    assert sum(counted.values()) == 2
