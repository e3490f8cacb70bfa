"""The uSD binary log reader on the real IMRCLab flights, and its one-line errors on damaged files."""

import struct
import zlib

import numpy as np
import pytest

from sfdeploy.errors import InputError
from sfdeploy.logs import REQUIRED_COLUMNS, read_any_log, read_usd, usd_to_flight_log


@pytest.fixture(scope="module")
def jana00(reference_dir):
    return reference_dir / "imrclab" / "flights" / "jana00.usd"


@pytest.fixture(scope="module")
def jana24(reference_dir):
    return reference_dir / "imrclab" / "flights" / "jana24.usd"


def test_real_log_events_and_rates(jana00):
    log = read_usd(jana00)
    assert log.version == 2
    assert set(log.events) == {"fixedFrequency", "estPose"}
    ff = log["fixedFrequency"]
    assert len(ff.variables) == 25 and ff.variables[0] == "stateEstimate.x" and ff.variables[-1] == "pm.vbatMV"
    assert len(ff) == 4643 and 480 < ff.rate_hz < 520
    assert np.all(np.diff(ff.timestamp) > 0)
    assert 9.0 < ff.timestamp[-1] - ff.timestamp[0] < 9.5  # "about 9 s"
    assert 80 < log["estPose"].rate_hz < 110
    # the mocap pose and the estimate agree (the estimator fuses it)
    est = log["estPose"]
    z_est = np.interp(est.timestamp, ff.timestamp, ff.data["stateEstimate.z"])
    assert np.median(np.abs(z_est - est.data["locSrv.z"])) < 0.01


def test_flight_log_columns_in_si(jana00):
    fl = read_any_log(jana00)
    assert set(REQUIRED_COLUMNS) <= set(fl.columns)
    assert fl["t"][0] == 0.0 and len(fl) == 4643
    for c in ("ref_x", "cmd_thrust", "cmd_wz"):
        assert np.isnan(fl[c]).all() and c in fl.meta["not_logged"]
    # figure-eight at 0.7 m: hovering height, unit quaternions, gravity on the accelerometer
    assert 0.65 < np.median(fl["z"]) < 0.75
    q = fl.stack("qw", "qx", "qy", "qz")
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-3) and np.median(fl["qw"]) > 0.99
    assert 9.6 < np.median(fl["az"]) < 10.1  # acc g -> m/s^2
    assert np.abs(fl["wx"]).max() < 2.0  # deg/s -> rad/s (raw peaks near 60 deg/s)
    assert 3.4 < np.median(fl["vbat"]) < 4.2  # mV -> V
    assert 0.5 < np.median(fl["m1"]) < 0.9  # PWM counts -> fraction
    assert 15000 < np.median(fl["rpm1"]) < 25000  # RPM kept
    assert fl.meta["rotor_directions"] == [1, -1, 1, -1]


def test_second_real_log(jana24):
    fl = usd_to_flight_log(read_usd(jana24))
    assert len(fl) == 7324 and np.ptp(fl["z"]) > 0.5  # random waypoints in a 1 m box


def _rewrite(src, dst, body_edit=None, keep=None, fix_crc=True):
    raw = src.read_bytes()
    body = bytearray(raw[:-4])
    if body_edit:
        body_edit(body)
    data = bytes(body) + (struct.pack("<I", zlib.crc32(bytes(body))) if fix_crc else raw[-4:])
    dst.write_bytes(data[:keep] if keep else data)
    return dst


def test_damaged_files_give_one_line_errors(jana00, tmp_path):
    def flip(b):
        b[2000] ^= 0x40

    def bad_event(b):
        b[0x1E7:0x1E9] = b"\x07\x00"  # the first record's event id -> 7 (undefined)

    cases = {
        "bad CRC32": _rewrite(jana00, tmp_path / "crc.usd", flip, fix_crc=False),
        "truncated": _rewrite(jana00, tmp_path / "cut.usd", keep=300_001),
        "unknown event id 7": _rewrite(jana00, tmp_path / "ev.usd", bad_event),
        "not a uSD log": _rewrite(jana00, tmp_path / "magic.usd", lambda b: b.__setitem__(0, 0x42)),
        "unsupported format version 9": _rewrite(jana00, tmp_path / "ver.usd", lambda b: b.__setitem__(1, 9)),
    }
    (tmp_path / "empty.usd").write_bytes(b"")
    cases["empty file"] = tmp_path / "empty.usd"
    (tmp_path / "hdr.usd").write_bytes(jana00.read_bytes()[:40])
    cases["truncated in the header"] = tmp_path / "hdr.usd"
    for needle, path in cases.items():
        with pytest.raises(InputError) as e:
            read_usd(path)
        assert needle in str(e.value) and "\n" not in str(e.value), (needle, str(e.value))


def test_read_any_log_dispatch(tmp_path):
    with pytest.raises(InputError, match="unknown log format '.ulg'"):
        read_any_log(tmp_path / "x.ulg")
    from sfdeploy.logs import REQUIRED_COLUMNS as cols, FlightLogWriter

    with FlightLogWriter(tmp_path / "f.csv", extra_columns=("vbat",)) as w:
        w.write({c: 1.0 for c in cols} | {"vbat": 3.9})
    fl = read_any_log(tmp_path / "f.csv")
    assert len(fl) == 1 and fl["vbat"][0] == 3.9
