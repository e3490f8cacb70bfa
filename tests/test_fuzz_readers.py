"""Every reader of a user's file, fuzzed (hypothesis): each input ends in a result or one short line of InputError,
in bounded time (a deadline per input) and memory (the process's peak RSS barely moves).

Inputs start from real files (a flight log, the IMRCLab uSD log and thrust-stand CSV, the vehicle file, a
firmware parameter set, the released policy's metadata) and are damaged: cells replaced by odd numbers and text,
lines cut or repeated, bytes flipped (the uSD CRC recomputed so decoding goes past it), YAML leaves replaced by any
value or the text by random characters. The fits behind ``calibrate flight`` and ``calibrate thrust-stand`` run on
what the readers accept, since that is where a value the reader let through would break.
"""

from __future__ import annotations

import atexit
import copy
import json
import math
import resource
import shutil
import struct
import tempfile
import zlib
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import torch

from sfdeploy.crazyflie.params import load_param_set
from sfdeploy.errors import InputError
from sfdeploy.logs import read_flight_log, read_usd, usd_to_flight_log
from sfdeploy.logs.flight_log import COLUMN_LIMITS, REQUIRED_COLUMNS
from sfdeploy.logs.thrust_stand import read_thrust_stand
from sfdeploy.paths import DEFAULT_POLICY, DEFAULT_VEHICLE, FIRMWARE_PARAMS_DIR
from sfdeploy.policy import PolicyMetadata, load_policy
from sfdeploy.policy.safe_load import safe_torch_load
from sfdeploy.sysid.flight import fit_flight
from sfdeploy.sysid.thrust import fit_thrust_stand
from sfdeploy.vehicle import load_vehicle

# deadline: wall time per input, generous because the test machine is shared (a hang or a blow-up still fails)
FUZZ = settings(max_examples=60, deadline=10_000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
WORK = Path(tempfile.mkdtemp(prefix="sfdeploy-fuzz-"))
atexit.register(shutil.rmtree, WORK, ignore_errors=True)
SIMPLEFLIGHT = load_vehicle(DEFAULT_VEHICLE)
LOG_COLUMNS = REQUIRED_COLUMNS + ("m1", "m2", "m3", "m4", "rpm1", "rpm2", "rpm3", "rpm4", "vbat", "az")

odd_cells = st.one_of(
    st.sampled_from(["", "nan", "-nan", "inf", "-inf", "1e308", "-1e308", "1e-320", "0", "-0", "1e6", "True",
                     '"1"', '"', "1,2", " ", "\x00", "0x10", "1_0", "١", "a" * 140_000]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(max_size=12))
any_value = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30), st.floats(), st.text(max_size=10)),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=12)


def one_line(e: InputError) -> None:
    text = str(e)
    assert text and "\n" not in text and len(text) < 600, text


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


@pytest.fixture(autouse=True)
def bounded_memory():
    """The peak RSS of the process grows by less than 300 MB over a whole fuzz test."""
    before = rss_mb()
    yield
    assert rss_mb() - before < 300


# -- flight logs (CSV + YAML sidecar) ---------------------------------------------------------------------------

def _log_lines(rows: int = 160) -> list[str]:
    lines = [",".join(LOG_COLUMNS)]
    for i in range(rows):
        t = 0.01 * i
        v = dict.fromkeys(LOG_COLUMNS, 0.0)
        v.update(t=t, x=0.1 * math.sin(t), z=1.0, qw=1.0, wx=0.2 * math.sin(7 * t), ref_z=1.0, cmd_thrust=0.315,
                 vbat=3.9, az=9.8, **{f"rpm{k}": 16000.0 + 500 * math.sin(5 * t + k) for k in range(1, 5)},
                 **{f"m{k}": 0.6 + 0.02 * math.sin(5 * t + k) for k in range(1, 5)})
        lines.append(",".join(repr(v[c]) for c in LOG_COLUMNS))
    return lines


LOG_LINES = _log_lines()


layout_keys = st.fixed_dictionaries({}, optional={"rotor_angles_deg": any_value, "rotor_directions": any_value,
                                                 "motor_order": any_value})
sidecars = st.one_of(
    st.none(),
    layout_keys.map(lambda d: yaml.safe_dump(d).encode()),
    st.dictionaries(st.text(max_size=8), any_value, max_size=5).map(lambda d: yaml.safe_dump(d).encode()),
    any_value.map(lambda v: yaml.safe_dump(v).encode()),
    st.binary(max_size=64),
    st.text(max_size=64).map(str.encode))


@st.composite
def damaged_logs(draw) -> tuple[str, bytes | None]:
    lines = list(LOG_LINES)
    if not draw(st.booleans()):  # half the cases damage only the sidecar, so the flight fit runs on them
        return "\n".join(lines) + "\n", draw(sidecars)
    for _ in range(draw(st.integers(0, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        cells = lines[i].split(",")
        cells[draw(st.integers(0, len(cells) - 1))] = draw(odd_cells)
        lines[i] = ",".join(cells)
    action = draw(st.sampled_from(["none", "cut", "repeat", "drop", "shuffle-header"]))
    if action == "cut":
        lines = lines[:draw(st.integers(0, len(lines)))]
    elif action == "repeat":
        i = draw(st.integers(1, len(lines) - 1))
        lines.insert(i, lines[i])
    elif action == "drop":
        del lines[draw(st.integers(0, len(lines) - 1))]
    elif action == "shuffle-header":
        lines[0] = ",".join(draw(st.permutations(lines[0].split(","))))
    text = "\n".join(lines) + draw(st.sampled_from(["\n", "", "\n\n", ",\n"]))
    if draw(st.booleans()):
        text = text[:draw(st.integers(0, len(text)))]
    sidecar = draw(sidecars)
    return text, sidecar


@FUZZ
@given(damaged_logs())
def test_flight_log_reader_and_flight_fit(case):
    text, sidecar = case
    path = WORK / "log.csv"
    path.write_text(text)
    side = path.with_suffix(".yaml")
    side.unlink(missing_ok=True)
    if sidecar is not None:
        side.write_bytes(sidecar)
    try:
        log = read_flight_log(path)
    except InputError as e:
        return one_line(e)
    assert isinstance(log.meta, dict) and np.isfinite(log["t"]).all()
    for name, x in log.columns.items():
        assert not (np.abs(x) > COLUMN_LIMITS.get(name, np.inf)).any(), name
    try:
        fit_flight(log, 0.0321, SIMPLEFLIGHT)
    except InputError as e:
        one_line(e)


# -- uSD binary logs ------------------------------------------------------------------------------------------

USD_HEADER_END = 0x1E7  # where jana00.usd's first record starts (tests/test_usd_log.py)


@pytest.fixture(scope="module")
def usd_bytes(reference_dir) -> bytes:
    return (reference_dir / "imrclab" / "flights" / "jana00.usd").read_bytes()


@FUZZ
@given(edits=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), max_size=6),
       cut=st.one_of(st.none(), st.floats(0, 1)), fix_crc=st.booleans(), header_only=st.booleans())
def test_usd_reader(usd_bytes, edits, cut, fix_crc, header_only):
    body = bytearray(usd_bytes[:-4])
    span = USD_HEADER_END if header_only else len(body)
    for where, value in edits:
        body[min(int(where * span), len(body) - 1)] = value
    data = bytes(body) + (struct.pack("<I", zlib.crc32(bytes(body))) if fix_crc else usd_bytes[-4:])
    if cut is not None:
        data = data[:int(cut * len(data))]
    path = WORK / "fuzz.usd"
    path.write_bytes(data)
    try:
        log = usd_to_flight_log(read_usd(path))
    except InputError as e:
        return one_line(e)
    assert np.isfinite(log["t"]).all()


# -- thrust-stand CSV -----------------------------------------------------------------------------------------

@FUZZ
@given(data=st.data())
def test_thrust_stand_reader_and_fit(reference_dir, data):
    lines = (reference_dir / "imrclab" / "thrust_stand" / "cf21_eckart1.csv").read_text().splitlines()
    for _ in range(data.draw(st.integers(0, 4))):
        i = data.draw(st.integers(0, len(lines) - 1))
        cells = lines[i].split(",")
        cells[data.draw(st.integers(0, len(cells) - 1))] = data.draw(odd_cells)
        lines[i] = ",".join(cells)
    lines = lines[:data.draw(st.integers(0, len(lines)))]
    path = WORK / "stand.csv"
    path.write_text("\n".join(lines) + "\n")
    columns = data.draw(st.one_of(st.none(), st.text(max_size=30),
                                  st.just("thrust=weight:g,pwm=pwm,vbat=vbat[V],rpm1=rpm1")))
    try:
        fit_thrust_stand(read_thrust_stand(path, columns=columns or None))
    except InputError as e:
        one_line(e)


# -- YAML: vehicle files, parameter sets ------------------------------------------------------------------------

VEHICLE = yaml.safe_load(DEFAULT_VEHICLE.read_text())


def _leaves(d, prefix=()):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _leaves(v, prefix + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _leaves(v, prefix + (i,))
    yield prefix


LEAVES = [p for p in _leaves(VEHICLE) if p]


def _replaced(doc, path, value):
    out = copy.deepcopy(doc)
    node = out
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return out


yaml_texts = st.one_of(
    st.tuples(st.sampled_from(LEAVES), any_value).map(lambda pv: yaml.safe_dump(_replaced(VEHICLE, *pv))),
    st.text(max_size=200),
    st.sampled_from(["&a [*a]", "a: &x 1\nb: *x\n", "!!python/object:os.system {}", "? [1]\n: 2", "a: !!binary ~~",
                     "a: 2001-02-30", "- " * 100, "[" * 500, "a: {b: [" * 40, "%YAML 9.9\n---\na: 1"]))


@FUZZ
@given(text=yaml_texts, as_bytes=st.binary(max_size=40), use_bytes=st.booleans())
def test_vehicle_reader(text, as_bytes, use_bytes):
    path = WORK / "vehicle.yaml"
    path.write_bytes(as_bytes if use_bytes else text.encode())
    try:
        v = load_vehicle(path)
    except InputError as e:
        return one_line(e)
    assert v.mass > 0 and v.max_collective_thrust() > v.weight


@FUZZ
@given(params=st.dictionaries(st.one_of(st.sampled_from(["pid_rate.roll_kp", "stabilizer.controller", "a.b"]),
                                        st.text(max_size=12)), any_value, max_size=6),
       extra=st.dictionaries(st.text(max_size=8), any_value, max_size=2), raw=st.one_of(st.none(), st.binary(max_size=60)))
def test_parameter_set_reader(params, extra, raw):
    path = WORK / "set.yaml"
    path.write_bytes(raw if raw is not None else yaml.safe_dump({"params": params, **extra}).encode())
    try:
        s = load_param_set(str(path))
    except InputError as e:
        return one_line(e)
    assert all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in s.values.values())
    assert FIRMWARE_PARAMS_DIR.is_dir()


# -- checkpoint metadata --------------------------------------------------------------------------------------

META = json.loads((DEFAULT_POLICY / "metadata.json").read_text())
META_LEAVES = [p for p in _leaves(META) if p and p[0] not in ("provenance",)]


@FUZZ
@given(edits=st.lists(st.tuples(st.sampled_from(META_LEAVES), any_value), min_size=1, max_size=3))
def test_checkpoint_metadata(edits):
    meta = META
    for path, value in edits:
        try:
            meta = _replaced(meta, path, value)
        except (TypeError, KeyError, IndexError):
            pass
    try:
        m = PolicyMetadata.from_dict(meta)
    except InputError as e:
        return one_line(e)
    assert 0.002 <= m.control_period <= 0.1 and all(1 <= h <= 1024 for h in m.hidden)
    assert 1 <= m.observation.future_points <= 100


@settings(FUZZ, max_examples=15)
@given(edits=st.lists(st.tuples(st.sampled_from([("control_period",), ("network", "actor_hidden"),
                                                 ("observation", "future_points"), ("observation", "attitude"),
                                                 ("observation", "time_repeat"), ("action", "thrust_full_scale")]),
                                any_value), min_size=1, max_size=2))
def test_checkpoint_files(released_checkpoint, edits):
    """Whole checkpoints with damaged metadata: loaded (weights checked against the metadata) or one line."""
    data = copy.deepcopy(released_checkpoint)
    for path, value in edits:
        data["metadata"] = _replaced(data["metadata"], path, value)
    out = WORK / "ckpt" / "checkpoint.pt"
    out.parent.mkdir(exist_ok=True)
    torch.save(data, out)
    try:
        pol = load_policy(out.parent)
    except InputError as e:
        return one_line(e)
    with torch.no_grad():
        assert pol.module(torch.zeros(1, pol.metadata.observation.dim)).shape == (1, 4)


@pytest.fixture(scope="module")
def released_checkpoint():
    return safe_torch_load(DEFAULT_POLICY / "checkpoint.pt")


# -- a PX4 bundle's px4_thrust.yaml ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def air_thrust() -> dict:
    from sfdeploy.px4.thrust import px4_thrust_for

    return px4_thrust_for(load_vehicle(DEFAULT_VEHICLE.parent / "air.yaml")).to_dict()


@FUZZ
@given(data=st.data())
def test_px4_thrust_file(air_thrust, data):
    from sfdeploy.px4.bundle import load_bundle_thrust

    good = air_thrust
    leaves = [p for p in _leaves(good) if p]
    doc = good
    for _ in range(data.draw(st.integers(1, 3))):
        try:
            doc = _replaced(doc, data.draw(st.sampled_from(leaves)), data.draw(any_value))
        except (TypeError, KeyError, IndexError):  # a parent replaced before
            pass
    bundle = WORK / "bundle"
    bundle.mkdir(exist_ok=True)
    (bundle / "px4_thrust.yaml").write_text(yaml.safe_dump(doc))
    try:
        thrust = load_bundle_thrust(bundle)
    except InputError as e:
        return one_line(e)
    assert math.isfinite(thrust.hover_thrust()) and 0.0 <= thrust.hover_thrust() <= 1.0
