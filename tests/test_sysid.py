"""System identification: ``sfdeploy calibrate`` on synthetic data from the simulator (known parameters)
and on the real IMRCLab Crazyflie data.

Synthetic data are made by running our simulator with a vehicle whose parameters differ from the
SimpleFlight template, and adding measurement noise:

- stand / motor test (``stand.csv``, Bitcraze system-id layout, 100 Hz): the vehicle sits on the
  ground (rate controller at 500 Hz, spin-up tau 60 ms, spin-down 100 ms, 20 ms command latency,
  cubic_vmotor thrust map, battery sagging from 4.15 V) and steps through 20 random commands held
  0.4 s each. Noise: load cell N(0, 1 mN), each rpm N(0, 100 rpm), vbat N(0, 5 mV); three load-cell
  spikes of +40 mN stand in for bumps on the stand (outliers);
- flight (``flight.csv``, our flight-log schema, 500 Hz): 4 s of open-loop multi-sine body-rate
  setpoints (three sines per axis, 0.5-3.7 Hz, 2.5 rad/s) and a thrust command 10 % around hover, with
  J = diag(16, 17.5, 29) 1e-6 kg m^2. Noise: gyro N(0, 0.005 rad/s), velocity N(0, 5 mm/s),
  accelerometer N(0, 0.05 m/s^2), each rpm N(0, 50 rpm).
"""

import json

import numpy as np
import pytest
import torch

from sfdeploy.cli.main import main
from sfdeploy.logs import FlightLogWriter
from sfdeploy.paths import DEFAULT_VEHICLE
from sfdeploy.sim import Simulator
from sfdeploy.sysid.pendulum import pendulum_inertia
from sfdeploy.units import fraction_to_pwm, rad_s_to_rpm
from sfdeploy.vehicle import load_vehicle, save_vehicle
from sfdeploy.vehicle.model import vehicle_from_dict

STAND = {"k_f": 1.95e-8, "tau_up": 0.06, "tau_down": 0.10, "delay": 0.02}
FLIGHT = {"k_f": 1.95e-8, "inertia": (1.6e-5, 1.75e-5, 2.9e-5)}
MASS = 0.0347


def _vehicle(**changes):
    d = load_vehicle(DEFAULT_VEHICLE).to_dict()
    d.update(changes)
    d["rate_controller"]["rate_hz"] = 500.0
    return vehicle_from_dict(d)


@pytest.fixture(scope="module")
def stand_csv(tmp_path_factory):
    v = _vehicle(mass=MASS, k_f=STAND["k_f"], motor_time_constant=STAND["tau_up"],
                 motor_time_constant_down=STAND["tau_down"],
                 thrust_map={"kind": "cubic_vmotor", "coeffs": [0.0, 0.02627, -0.005294, 0.003127]})
    sim = Simulator(v, 1, dt=0.01, seed=0, effects={"battery_sag": {"v_full": 4.15, "drain": 0.02, "load_drop": 0.2},
                                                    "latency": {"delay": STAND["delay"]}})
    sim.reset(p=torch.zeros(1, 3), hover=False)
    rng = np.random.default_rng(1)
    rows = []
    for level in np.concatenate(([0.0], rng.uniform(0.2, 0.6, 20))):
        for _ in range(40):  # the logger samples the state and the command just sent, then the vehicle moves
            s = sim.state
            rows.append([float(sim.t[0]), float(sim.specific_force[0, 2]) * v.mass, level, float(s.vbat[0]),
                         *s.rotor_speed[0].tolist()])
            sim.step(torch.tensor([level]), torch.zeros(1, 3))
    assert float(sim.state.p[0, 2]) == 0.0  # never lifted off: a stand
    a = np.array(rows)
    n = len(a)
    thrust = a[:, 1] + rng.normal(0, 1e-3, n)
    thrust[[315, 515, 715]] += 0.04  # bumps on the stand, in steady parts (0.35 s after a step)
    rpm = rad_s_to_rpm(a[:, 4:]) + rng.normal(0, 100, (n, 4))
    vbat = a[:, 3] + rng.normal(0, 0.005, n)
    pwm = np.round(fraction_to_pwm(a[:, 2]))
    path = tmp_path_factory.mktemp("stand") / "stand.csv"
    lines = ["time[s], thrust[N], pwm, vbat[V], rpm1, rpm2, rpm3, rpm4, v[V], i[A], p[W], thrust_cmd[PWM]"]
    for i in range(n):
        lines.append(f"{a[i, 0]:.3f},{thrust[i]:.5f},{pwm[i]:.0f},{vbat[i]:.3f},"
                     + ",".join(f"{r:.0f}" for r in rpm[i]) + f",{vbat[i]:.3f},1.0,1.0,{pwm[i]:.0f}")
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def flight_csv(tmp_path_factory):
    v = _vehicle(mass=MASS, k_f=FLIGHT["k_f"], max_rotor_speed=2700.0, inertia=list(FLIGHT["inertia"]),
                 motor_time_constant=0.03)
    folder = tmp_path_factory.mktemp("flight")
    save_vehicle(v, folder / "truth.yaml")
    sim = Simulator(v, 1, dt=0.002, seed=0, ground=False)
    sim.reset()
    rng = np.random.default_rng(2)
    freqs = np.array([[0.7, 1.9, 3.1], [0.9, 2.3, 3.7], [0.5, 1.3, 2.9]])
    phase = rng.uniform(0, 2 * np.pi, (3, 3))
    hover = v.hover_command()
    cols = ("t_vehicle", "m1", "m2", "m3", "m4", "rpm1", "rpm2", "rpm3", "rpm4", "vbat", "ax", "ay", "az")
    with FlightLogWriter(folder / "flight.csv", extra_columns=cols) as w:
        for k in range(2000):
            t = k * 0.002
            s = sim.state
            row = {"t": float(sim.t[0]), "t_vehicle": float(sim.t[0]), "vbat": float(s.vbat[0])}
            for i, c in enumerate("xyz"):
                row[c] = float(s.p[0, i])
                row["v" + c] = float(s.v[0, i]) + rng.normal(0, 0.005)
                row["w" + c] = float(s.w[0, i]) + rng.normal(0, 0.005)
                row["a" + c] = float(sim.specific_force[0, i]) + rng.normal(0, 0.05)
            row.update({"q" + c: float(s.q[0, i]) for i, c in enumerate("wxyz")})
            for i in range(4):
                row[f"rpm{i + 1}"] = float(rad_s_to_rpm(s.rotor_speed[0, i])) + rng.normal(0, 50)
                row[f"m{i + 1}"] = float(sim.motor_command[0, i])
            w.write(row)
            rates = 2.5 * np.sin(2 * np.pi * freqs * t + phase).sum(axis=1) / 3
            sim.step(torch.tensor([hover * (1 + 0.1 * np.sin(2 * np.pi * 0.8 * t))]),
                     torch.as_tensor(rates, dtype=torch.float32)[None])
    return folder / "flight.csv", folder / "truth.yaml"


def _json(capsys, argv):
    assert main(argv + ["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    return out, {v["name"]: v for r in out["reports"] for v in r["values"]}


def test_synthetic_thrust_stand_recovers_k_f(stand_csv, capsys):
    out, v = _json(capsys, ["calibrate", "thrust-stand", str(stand_csv)])
    assert v["k_f"]["value"] == pytest.approx(STAND["k_f"], rel=0.01)
    counts = out["reports"][0]["counts"]
    assert counts["outliers (rejected)"] >= 3 and counts["transient (rejected)"] > 200
    assert v["cubic_vmotor held-out RMS"]["note"].startswith("selected")  # the battery sags: v_motor wins
    assert v["cubic_vmotor held-out RMS"]["value"] < v["quadratic_pwm held-out RMS"]["value"]
    assert not v["k_f motor 1"]["excited"]  # identical motors on one load cell: not separable


def test_synthetic_motor_time_constants_and_delay(stand_csv, capsys):
    _, v = _json(capsys, ["calibrate", "motor", str(stand_csv)])
    assert v["motor time constant (spin-up)"]["value"] == pytest.approx(STAND["tau_up"], rel=0.05)
    assert v["motor time constant (spin-down)"]["value"] == pytest.approx(STAND["tau_down"], rel=0.05)
    assert v["motor delay"]["value"] == pytest.approx(STAND["delay"], abs=0.003)


def test_synthetic_flight_recovers_inertia_and_k_f(flight_csv, capsys):
    log, truth = flight_csv
    _, v = _json(capsys, ["calibrate", "flight", str(log), "--mass", str(MASS), "--vehicle", str(truth)])
    for name, true in zip(("Ixx", "Iyy", "Izz"), FLIGHT["inertia"]):
        assert v[name]["value"] == pytest.approx(true, rel=0.05) and v[name]["excited"]
        assert 0 < v[name]["std"] < 0.05 * true
    assert v["k_f"]["value"] == pytest.approx(FLIGHT["k_f"], rel=0.02)


def test_real_thrust_stand_k_f(reference_dir, capsys):
    _, v = _json(capsys, ["calibrate", "thrust-stand", str(reference_dir / "imrclab/thrust_stand/cf21_eckart1.csv")])
    assert 1.9e-8 < v["k_f"]["value"] < 2.1e-8


def test_real_flight_thrust_coefficient_and_inertia(reference_dir, capsys):
    _, stand = _json(capsys, ["calibrate", "thrust-stand", str(reference_dir / "imrclab/thrust_stand/cf21_eckart1.csv")])
    _, v = _json(capsys, ["calibrate", "flight", str(reference_dir / "imrclab/flights/jana00.usd"), "--mass", "0.0347"])
    assert v["k_f"]["value"] == pytest.approx(stand["k_f"]["value"], rel=0.05)
    assert v["k_f (accelerometer)"]["value"] == pytest.approx(v["k_f"]["value"], rel=0.03)
    for name in ("Ixx", "Iyy"):
        assert 1.2e-5 < v[name]["value"] < 2.0e-5 and v[name]["excited"] and 0 < v[name]["std"] < 0.1 * v[name]["value"]
    assert not v["Izz"]["excited"]  # a figure-eight barely yaws


def test_real_flight_with_dead_rpm_sensor(reference_dir, capsys):
    out, v = _json(capsys, ["calibrate", "flight", str(reference_dir / "imrclab/flights/jana24.usd"), "--mass", "0.0347"])
    assert any("rpm1 reads implausibly low in 100% of the flight" in n for n in out["reports"][0]["notes"])
    assert 1.8e-8 < v["k_f"]["value"] < 2.2e-8


def test_two_commands_from_stand_to_flying_vehicle(reference_dir, tmp_path, capsys):
    out = tmp_path / "cf21_test.yaml"
    assert main(["calibrate", "thrust-stand", str(reference_dir / "imrclab/thrust_stand/cf21_eckart1.csv"),
                 "-o", str(out), "--from", str(DEFAULT_VEHICLE), "--mass", "0.0347", "--plot"]) == 0
    text = capsys.readouterr().out
    assert "vehicle file:" in text and (tmp_path / "cf21_test_thrust_stand.png").stat().st_size > 10_000
    v = load_vehicle(out)
    assert v.mass == 0.0347 and v.thrust_map.kind == "cubic_vmotor" and 1.9e-8 < v.k_f < 2.1e-8
    assert v.inertia == load_vehicle(DEFAULT_VEHICLE).inertia  # not fitted: kept from the template
    assert v.provenance["k_f"]["method"].startswith("thrust stand") and "cf21_eckart1.csv" in v.provenance["k_f"]["source"]
    assert out.read_text().startswith("# Written by: sfdeploy calibrate thrust-stand")
    assert main(["fly", "--vehicle", str(out), "--laps", "1", "--skip-laps", "0", "--no-plot", "-o", str(tmp_path),
                 "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert not res["crashed"] and res["med_m"] < 0.1


def test_update_keeps_other_fields_and_records_provenance(stand_csv, tmp_path, capsys):
    target = tmp_path / "veh.yaml"
    target.write_text(DEFAULT_VEHICLE.read_text())
    assert main(["calibrate", "motor", str(stand_csv), "--vehicle", str(target), "--update"]) == 0
    capsys.readouterr()
    v, base = load_vehicle(target), load_vehicle(DEFAULT_VEHICLE)
    assert v.motor_time_constant == pytest.approx(STAND["tau_up"], rel=0.05)
    assert v.motor_time_constant_down == pytest.approx(STAND["tau_down"], rel=0.05)
    assert (v.k_f, v.mass, v.inertia, v.thrust_map) == (base.k_f, base.mass, base.inertia, base.thrust_map)
    assert v.provenance["motor_time_constant"]["source"].endswith("stand.csv")
    assert "all" in v.provenance  # the template's own provenance is kept
    # the pendulum writes one inertia entry
    assert main(["calibrate", "pendulum", "--kind", "bifilar", "--length", "0.5", "--spacing", "0.05", "--mass", "0.0347",
                 "--period", "1.30", "1.32", "1.31", "--vehicle", str(target), "--update"]) == 0
    expected = pendulum_inertia("bifilar", 0.5, 0.025, 0.0347, 1.31)
    assert load_vehicle(target).inertia[2][2] == pytest.approx(expected)
    assert load_vehicle(target).inertia[0][0] == base.inertia[0][0]


def test_pendulum_formulas():
    # bifilar: I = m g b^2 T^2 / (4 pi^2 L); trifilar the same with the wire radius r
    assert pendulum_inertia("bifilar", 1.0, 0.1, 1.0, 2.0) == pytest.approx(9.81 * 0.01 * 4 / (4 * np.pi**2))
    assert pendulum_inertia("trifilar", 0.5, 0.05, 0.0347, 1.0) == pytest.approx(0.0347 * 9.81 * 0.0025 / (2 * np.pi**2))


def _error(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err
    return err


def test_bad_input_one_line_errors(tmp_path, reference_dir, capsys):
    (tmp_path / "empty.csv").write_text("")
    assert "empty file" in _error(capsys, ["calibrate", "thrust-stand", str(tmp_path / "empty.csv")])
    (tmp_path / "nothing.csv").write_text("pwm,vbat[V]\n30000,3.9\n")
    assert "needs a pwm column and a thrust column" in _error(capsys, ["calibrate", "thrust-stand",
                                                                         str(tmp_path / "nothing.csv")])
    (tmp_path / "pounds.csv").write_text("pwm,thrust[lb]\n30000,0.1\n")
    assert "unit 'lb' is not one for thrust" in _error(capsys, ["calibrate", "thrust-stand",
                                                                  str(tmp_path / "pounds.csv")])
    (tmp_path / "text.csv").write_text("pwm,vbat[V],rpm1,rpm2,rpm3,rpm4, weight\n30000,3.9,15000,15000,15000,15000,abc\n")
    err = _error(capsys, ["calibrate", "thrust-stand", str(tmp_path / "text.csv")])
    assert "line 2" in err and "'abc' is not a number" in err
    assert "missing column 'time[s]'" in _error(capsys, ["calibrate", "motor",
                                                        str(reference_dir / "imrclab/thrust_stand/cf21_eckart1.csv")])
    err = _error(capsys, ["calibrate", "thrust-stand", str(tmp_path / "text.csv"), "--columns", "thrust=load:kg"])
    assert "unknown unit 'kg'" in err
    raw = (reference_dir / "imrclab/flights/jana00.usd").read_bytes()
    (tmp_path / "crc.usd").write_bytes(raw[:1000] + bytes([raw[1000] ^ 1]) + raw[1001:])
    assert "bad CRC32" in _error(capsys, ["calibrate", "flight", str(tmp_path / "crc.usd"), "--mass", "0.0347"])
    (tmp_path / "cut.usd").write_bytes(raw[: len(raw) // 2])
    assert "truncated" in _error(capsys, ["calibrate", "flight", str(tmp_path / "cut.usd"), "--mass", "0.0347"])
    assert "not found" in _error(capsys, ["calibrate", "flight", str(tmp_path / "none.usd"), "--mass", "0.0347"])


def test_explicit_column_mapping(tmp_path, capsys):
    src = "load_g,cmd,volts,speed\n" + "".join(
        f"{4 * 2.0e-8 * (w * 2 * np.pi / 60) ** 2 / 9.81 * 1000:.4f},{c:.0f},3.9,{w:.0f}\n"
        for c, w in zip(np.linspace(20000, 60000, 30), np.linspace(12000, 24000, 30)))
    (tmp_path / "odd.csv").write_text(src)
    _, v = _json(capsys, ["calibrate", "thrust-stand", str(tmp_path / "odd.csv"), "--columns",
                          "thrust=load_g:g,pwm=cmd,vbat=volts,rpm1=speed,rpm2=speed,rpm3=speed,rpm4=speed"])
    assert v["k_f"]["value"] == pytest.approx(2.0e-8, rel=1e-3)


def _stand_rows(k_f: float, unit: str) -> list[tuple]:
    """(pwm, vbat, rpm, total thrust in ``unit``) of a four-rotor stand with thrust k_f omega^2 per rotor."""
    rows = []
    for c, w in zip(np.linspace(20000, 60000, 30), np.linspace(12000, 24000, 30)):
        thrust = 4 * k_f * (w * 2 * np.pi / 60) ** 2
        rows.append((c, 3.9 - c / 4e5, w, thrust * 1000 / 9.81 if unit == "g" else thrust))
    return rows


@pytest.mark.parametrize("header, unit", [
    ("pwm,vbat[V],rpm1,rpm2,rpm3,rpm4,thrust[g]", "g"),  # IMRCLab's newer stand files
    ("thrust[N],pwm,vbat[V],rpm1,rpm2,rpm3,rpm4", "N"),
    ("weight[g],pwm,vbat[V],rpm1,rpm2,rpm3,rpm4,v[V],i[A],p[W]", "g"),
    ("pwm,vbat[V],rpm1,rpm2,rpm3,rpm4,force[N]", "N"),
    ("PWM, VBat [V], RPM1, RPM2, RPM3, RPM4, Thrust [g]", "g"),
])
def test_stand_headers_with_units_read_without_columns(tmp_path, capsys, header, unit):
    rows = _stand_rows(2.0e-8, unit)
    names = [h.strip().lower().replace(" ", "") for h in header.split(",")]
    lines = [header]
    for c, v, w, t in rows:
        value = {"pwm": c, "vbat[v]": v, "rpm1": w, "rpm2": w, "rpm3": w, "rpm4": w, "v[v]": v, "i[a]": 1.0, "p[w]": 4.0}
        lines.append(",".join(f"{value.get(n, t):.8g}" for n in names))
    (tmp_path / "stand.csv").write_text("\n".join(lines) + "\n")
    out, v = _json(capsys, ["calibrate", "thrust-stand", str(tmp_path / "stand.csv")])
    assert v["k_f"]["value"] == pytest.approx(2.0e-8, rel=1e-3)
    notes = out["reports"][0]["notes"]
    thrust_col = next(h.strip() for h in header.split(",") if h.strip().lower().startswith(("thrust", "weight", "force")))
    assert any(n.startswith("columns: ") and f"thrust = {thrust_col} ({unit})" in n and "rpm1..4 = " in n
               for n in notes), notes
    if "v[V]" in header:
        assert any("not used: v[V], i[A], p[W]" in n for n in notes), notes


def test_stand_without_thrust_fits_the_rotor_speed_map_and_says_k_f_needs_thrust(tmp_path, capsys):
    lines = ["pwm,vbat[V],rpm1,rpm2,rpm3,rpm4"] + [f"{c:.0f},{v:.4f},{w:.1f},{w:.1f},{w:.1f},{w:.1f}"
                                                 for c, v, w, _ in _stand_rows(2.0e-8, "N")]
    (tmp_path / "speeds.csv").write_text("\n".join(lines) + "\n")
    out, v = _json(capsys, ["calibrate", "thrust-stand", str(tmp_path / "speeds.csv")])
    assert "k_f" not in v and "omega map w1" in v
    assert any("k_f and the thrust map need a thrust column" in n for n in out["reports"][0]["notes"])
