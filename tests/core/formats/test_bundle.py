"""Session bundles: round trips (folder, zip, bytes) and every validation problem."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from calib_core.errors import InvalidInputError, TooLargeError
from calib_core.formats import (
    bundle_to_zip_bytes,
    read_bundle,
    read_ground_truth,
    session_differences,
    write_bundle,
    write_npy,
    write_npz,
)
from calib_core.formats.images import encode_png

from .conftest import synthetic_cloud, synthetic_session


def test_roundtrip_folder(tmp_path, session):
    out = write_bundle(session, tmp_path / "b", ground_truth={"cam2tool": np.eye(4)})
    back = read_bundle(out)
    assert session_differences(session, back) == []
    assert read_ground_truth(out) == {"cam2tool": np.eye(4).tolist()}
    assert (out / "cal" / "P0.npy").is_file() and (out / "verify" / "V_0_x.png").is_file()
    # a path to session.json itself works too
    assert session_differences(session, read_bundle(out / "session.json")) == []


def test_roundtrip_zip_path_and_bytes(tmp_path):
    s = synthetic_session(1, colour=True)
    z = write_bundle(s, tmp_path / "b.zip")
    assert zipfile.is_zipfile(z)
    assert session_differences(s, read_bundle(z)) == []
    data = bundle_to_zip_bytes(s)
    assert session_differences(s, read_bundle(data)) == []
    assert read_ground_truth(data) is None


def test_roundtrip_npz_clouds_and_16bit(tmp_path):
    s = synthetic_session(2, verification=False)
    s.stations[0].image = (s.stations[0].image.astype(np.uint16) * 257)
    out = write_bundle(s, tmp_path / "b", cloud_format="npz")
    back = read_bundle(out)
    assert back.stations[0].image.dtype == np.uint16
    assert session_differences(s, back) == []
    assert back.verification_stations == []


def test_zipped_folder_with_one_top_directory(tmp_path, session):
    out = write_bundle(session, tmp_path / "mysession")
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for f in out.rglob("*"):
            if f.is_file():
                zf.write(f, f"mysession/{f.relative_to(out).as_posix()}")
    assert session_differences(session, read_bundle(buf.getvalue())) == []


def test_write_refuses_station_without_image(tmp_path, session):
    session.stations[1].image = None
    with pytest.raises(InvalidInputError, match="station P1 has no image"):
        write_bundle(session, tmp_path / "b")
    with pytest.raises(InvalidInputError, match="cloud_format 'pcd'"):
        bundle_to_zip_bytes(synthetic_session(0), cloud_format="pcd")


# --------------------------------------------------------------------------- problems


def _bundle(tmp_path: Path, edit, *, files: dict | None = None) -> Path:
    """Write the synthetic bundle, let ``edit(doc)`` change session.json, return the folder."""
    out = write_bundle(synthetic_session(0), tmp_path / "b")
    doc = json.loads((out / "session.json").read_text())
    edit(doc)
    (out / "session.json").write_text(json.dumps(doc))
    for rel, data in (files or {}).items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(data)
    return out


def _problems(path) -> list[dict]:
    with pytest.raises(InvalidInputError) as ei:
        read_bundle(path)
    return ei.value.fields["problems"]


def test_collects_every_problem_with_json_paths(tmp_path):
    def edit(doc):
        doc["calibration"]["stations"][1]["tcp"] = [1, 2]
        doc["format"] = "something"
        doc["version"] = 2
        doc["extra"] = 1
        doc["calibration"]["touches"][0]["base"] = "x"

    out = _bundle(tmp_path, edit)
    with pytest.raises(InvalidInputError, match=r"5 problems") as ei:
        read_bundle(out)
    msg = ei.value.message
    assert ("calibration.stations[1].tcp: must be three numbers [x, y, z] in mm, got [1, 2]"
            in msg)
    paths = {p["path"] for p in ei.value.fields["problems"]}
    assert paths == {"calibration.stations[1].tcp", "format", "version", "extra",
                     "calibration.touches[0].base"}


@pytest.mark.parametrize(
    ("edit", "path", "match"),
    [
        (lambda d: d.update(units="inch"), "units", 'must be "mm" or "m"'),
        (lambda d: d.pop("board"), "board", "missing"),
        (lambda d: d["board"].update(cols=1), "board.cols", "integer 2..64"),
        (lambda d: d["board"].update(diameter_mm=40.0), "board.diameter_mm", "overlap"),
        (lambda d: d["board"].update(colour="red"), "board.colour", "unknown key"),
        (lambda d: d["board"].pop("rows"), "board.rows", "missing"),
        (lambda d: d.update(board=[1]), "board", "must be an object"),
        (lambda d: d["meta"].update(tolerance_mm=-1), "meta.tolerance_mm", "positive number"),
        (lambda d: d["meta"].update(created="yesterday"), "meta.created", "ISO 8601"),
        (lambda d: d["meta"].update(operator=3), "meta.operator", "must be a string"),
        (lambda d: d.update(meta=[]), "meta", "must be an object"),
        (lambda d: d.update(camera={"fx": -1, "fy": 1, "cx": 0, "cy": 0}), "camera.fx",
         "positive number"),
        (lambda d: d.update(camera={"fx": 1, "fy": 1, "cx": 0}), "camera.cy", "missing"),
        (lambda d: d.update(camera={"fx": 1, "fy": 1, "cx": 0, "cy": 0, "distortion": [1, 2]}),
         "camera.distortion", "coefficients"),
        (lambda d: d.update(camera={"fx": 1, "fy": 1, "cx": 0, "cy": 0, "k": 1}), "camera.k",
         "unknown key"),
        (lambda d: d.pop("calibration"), "calibration", "missing"),
        (lambda d: d.update(calibration=3), "calibration", "must be an object"),
        (lambda d: d["calibration"].pop("touches"), "calibration.touches", "missing"),
        (lambda d: d["calibration"].update(touches={}), "calibration.touches", "must be a list"),
        (lambda d: d["calibration"].update(stations=[]), "calibration.stations", "non-empty"),
        (lambda d: d["calibration"].update(extra=1), "calibration.extra", "unknown key"),
        (lambda d: d["calibration"]["touches"][0].update(corner="E"),
         "calibration.touches[0].corner", "unknown corner"),
        (lambda d: d["calibration"]["touches"][3].update(circle=[20, 0]),
         "calibration.touches[3].circle", "not on a 11×4 board"),
        (lambda d: d["calibration"]["touches"][3].update(circle=[1.5, 0]),
         "calibration.touches[3].circle", "two integers"),
        (lambda d: d["calibration"]["touches"][0].update(circle=[0, 0]),
         "calibration.touches[0]", "not both"),
        (lambda d: d["calibration"]["touches"][0].pop("corner"),
         "calibration.touches[0]", "needs \"corner\""),
        (lambda d: d["calibration"]["touches"][0].pop("base"),
         "calibration.touches[0].base", "missing"),
        (lambda d: d["calibration"]["touches"].append(7), "calibration.touches[4]",
         "must be an object"),
        (lambda d: d["calibration"]["stations"].append("P9"), "calibration.stations[3]",
         "must be an object"),
        (lambda d: d["calibration"]["stations"][0].update(tcp=[1, 2, float("nan")]),
         "calibration.stations[0].tcp", "three numbers"),
        (lambda d: d["calibration"]["stations"][0].update(name=""),
         "calibration.stations[0].name", "non-empty string"),
        (lambda d: d["calibration"]["stations"][1].update(name="P0"),
         "calibration.stations[1].name", "duplicate station name 'P0'"),
        (lambda d: d["calibration"]["stations"][0].update(colour=1),
         "calibration.stations[0].colour", "unknown key"),
        (lambda d: d["calibration"]["stations"][0].pop("cloud"),
         "calibration.stations[0].cloud", "missing"),
        (lambda d: d["calibration"]["stations"][0].update(units="cm"),
         "calibration.stations[0].units", 'must be "mm" or "m"'),
        (lambda d: d["calibration"]["stations"][0].update(camera={"fx": 1}),
         "calibration.stations[0].camera.fy", "missing"),
        (lambda d: d["calibration"]["stations"][0].update(cloud="../../etc/passwd"),
         "calibration.stations[0].cloud", r"inside the bundle \('\.\.' is not allowed\)"),
        (lambda d: d["calibration"]["stations"][0].update(cloud="/etc/passwd"),
         "calibration.stations[0].cloud", "absolute path"),
        (lambda d: d["calibration"]["stations"][0].update(image="C:/x.png"),
         "calibration.stations[0].image", "absolute path"),
        (lambda d: d["calibration"]["stations"][0].update(image="cal\\P0.png"),
         "calibration.stations[0].image", "forward slashes"),
        (lambda d: d["calibration"]["stations"][0].update(image=3),
         "calibration.stations[0].image", "relative file path"),
        (lambda d: d["calibration"]["stations"][0].update(cloud="cal/missing.npy"),
         "calibration.stations[0].cloud", "file not found in the bundle"),
        (lambda d: d["calibration"]["stations"][0].update(image="cal/P1.npy"),
         "calibration.stations[0].image", "unknown image format '.npy'"),
        (lambda d: d["calibration"]["stations"][0].update(cloud="cal/P1.png"),
         "calibration.stations[0].cloud", "unknown point-cloud format '.png'"),
        (lambda d: d["calibration"]["stations"][0].update(units="m"),
         "calibration.stations[0].cloud", "suggests millimetres"),
        (lambda d: d["verification"].update(stations=None), "verification.stations",
         "non-empty list"),
    ],
)
def test_each_problem(tmp_path, edit, path, match):
    probs = _problems(_bundle(tmp_path, edit))
    hits = [p for p in probs if p["path"] == path]
    assert hits, probs
    assert any(__import__("re").search(match, p["message"]) for p in hits), hits


def test_units_problem_message_exact(tmp_path):
    rng = np.random.default_rng(3)
    cloud_m = synthetic_cloud(rng, z_mm=1150.0) / 1000.0
    out = _bundle(tmp_path, lambda d: None, files={"cal/P0.npy": write_npy(cloud_m)})
    probs = _problems(out)
    assert probs[0]["path"] == "calibration.stations[0].cloud"
    assert "suggests metres, but units 'mm' were declared: set \"units\": \"m\" for this station" \
        in probs[0]["message"]
    # declaring the station's units fixes it, and the cloud is converted to mm
    doc = json.loads((out / "session.json").read_text())
    doc["calibration"]["stations"][0]["units"] = "m"
    (out / "session.json").write_text(json.dumps(doc))
    s = read_bundle(out)
    z = s.stations[0].cloud[..., 2]
    assert 1100 < np.nanmedian(z) < 1200


def test_image_cloud_size_mismatch(tmp_path):
    img = np.zeros((20, 30), np.uint8)
    probs = _problems(_bundle(tmp_path, lambda d: None, files={"cal/P0.png": encode_png(img)}))
    assert probs[0]["path"] == "calibration.stations[0].cloud"
    assert "the cloud is 40×30 but the image is 30×20 (W×H)" in probs[0]["message"]


def test_station_without_image_uses_intensity(tmp_path):
    rng = np.random.default_rng(4)
    xyz = synthetic_cloud(rng)
    gray = rng.integers(0, 256, xyz.shape[:2], dtype=np.uint8)

    def edit(doc):
        st = doc["calibration"]["stations"][0]
        st.pop("image")
        st["cloud"] = "cal/P0.npz"

    s = read_bundle(_bundle(tmp_path, edit, files={"cal/P0.npz": write_npz(xyz, gray)}))
    assert np.array_equal(s.stations[0].image, gray)


def test_station_without_image_nor_intensity(tmp_path):
    probs = _problems(_bundle(tmp_path, lambda d: d["calibration"]["stations"][0].pop("image")))
    assert probs == [{"path": "calibration.stations[0].image",
                      "message": "no image given and the cloud has no intensity channel",
                      "hint": "add \"image\": \"<file>.png\" to the station",
                      # the sentence codes the wizard translates (calib_core/messages.py)
                      "code": "bundle_no_image", "params": {},
                      "hint_items": [{"code": "hint_bundle_add_image", "params": {},
                                      "message": "add \"image\": \"<file>.png\" to the station"}]}]


def test_not_json_and_no_session_json(tmp_path):
    out = _bundle(tmp_path, lambda d: None)
    (out / "session.json").write_text("{nope")
    with pytest.raises(InvalidInputError, match="not valid JSON"):
        read_bundle(out)
    (out / "session.json").write_text("[]")
    with pytest.raises(InvalidInputError, match="must hold a JSON object"):
        read_bundle(out)
    (out / "session.json").unlink()
    with pytest.raises(InvalidInputError, match="no session.json at the root"):
        read_bundle(out)
    with pytest.raises(InvalidInputError, match="no such bundle"):
        read_bundle(tmp_path / "absent")
    with pytest.raises(InvalidInputError, match="not a valid zip"):
        read_bundle(b"not a zip")


def test_symlink_escaping_folder_refused(tmp_path):
    secret = tmp_path / "secret.npy"
    secret.write_bytes(write_npy(synthetic_cloud(np.random.default_rng(0))))
    out = _bundle(tmp_path, lambda d: d["calibration"]["stations"][0].update(cloud="cal/l.npy"))
    (out / "cal" / "l.npy").symlink_to(secret)
    probs = _problems(out)
    assert probs[0]["path"] == "calibration.stations[0].cloud"
    assert "outside the bundle folder" in probs[0]["message"]


# --------------------------------------------------------------------------- zip safety


def _zip(members: dict[str, bytes], method=zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=method) as zf:
        for n, d in members.items():
            zf.writestr(zipfile.ZipInfo(n), d, compress_type=method)
    return buf.getvalue()


@pytest.mark.parametrize("member", ["../evil.txt", "a/../../evil.txt", "/etc/evil",
                                    "C:/evil.txt", "..\\evil.txt"])
def test_zip_slip_refused(member):
    data = _zip({"session.json": b"{}", member: b"x"})
    with pytest.raises(InvalidInputError, match="refused \\(zip-slip\\)"):
        read_bundle(data)


def test_zip_bomb_refused_before_decompressing():
    data = _zip({"session.json": b"{}", "cal/P0.npy": b"\0" * (20 * 1024 * 1024)})
    assert len(data) < 100_000
    with pytest.raises(TooLargeError, match="would expand .*zip bomb"):
        read_bundle(data)


def test_zip_total_size_and_count_caps(tmp_path, session):
    data = bundle_to_zip_bytes(session)
    with pytest.raises(TooLargeError, match="more than the limit of 1,000"):
        read_bundle(data, max_total_bytes=1000)
    with pytest.raises(TooLargeError, match="members, more than the limit of 3"):
        read_bundle(data, max_files=3)
    many = _zip({f"f{i}": b"" for i in range(2001)})
    with pytest.raises(TooLargeError, match="2001 members"):
        read_bundle(many)


def test_zip_corrupt_member(session):
    data = bytearray(bundle_to_zip_bytes(session))
    i = data.find(b"\x93NUMPY")
    data[i + 200 : i + 300] = b"\xff" * 100  # stored member: CRC mismatch
    with pytest.raises(InvalidInputError, match="corrupt zip member"):
        read_bundle(bytes(data))
