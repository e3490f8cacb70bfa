"""The flight loop over the in-process simulator link: logs, safety stops, Ctrl-C."""

import dataclasses

import numpy as np
import pytest
import torch

from sfdeploy.control import GeometricController, PolicyController
from sfdeploy.errors import InputError, SafetyStop
from sfdeploy.flight.safety import SafetyConfig, SafetyMonitor
from sfdeploy.flight.session import FlyOptions, fly
from sfdeploy.links.base import StateSample
from sfdeploy.links.sim_link import SimLink
from sfdeploy.logs import FlightLogWriter, read_flight_log
from sfdeploy.trajectories import make_trajectory
from sfdeploy.types import CTBR


def _fly(tmp_path, vehicle, controller, traj=None, **link_kw):
    traj = traj or make_trajectory("figure8", "normal", laps=1)
    link = SimLink(vehicle, **link_kw)
    return fly(link, controller, traj, FlyOptions(out_dir=tmp_path, name="f", skip_laps=0), SafetyConfig(), {})


def test_policy_flight_writes_complete_log_and_plot(tmp_path, vehicle, released_policy):
    s = _fly(tmp_path, vehicle, PolicyController(released_policy))
    assert s.result.completed and s.metrics.med < 0.08  # one lap, including the start from hover
    log = read_flight_log(s.log_path)
    assert len(log) == 550 and log.meta["complete"] and log.meta["summary"]["completed"]
    for c in ("t_host", "t_vehicle", "m1", "rpm4", "vbat", "az"):
        assert c in log
    assert np.allclose(np.diff(log["t"]), 0.01)
    assert np.median(log["az"]) == pytest.approx(9.81, rel=0.1)
    assert s.plot_path.is_file() and s.plot_path.stat().st_size > 10_000


def test_takeoff_and_landing_from_the_ground(tmp_path, vehicle):
    s = _fly(tmp_path, vehicle, GeometricController(vehicle), on_ground=True)
    log = read_flight_log(s.log_path)
    assert log["z"][0] == 0.0 and log["z"].max() > 0.95 and log["z"][-1] < 0.1
    assert s.result.completed and s.metrics.med < 0.05


class _Scripted:
    """The baseline, with a fault injected at step ``at``."""

    def __init__(self, vehicle, at, fault):
        self.inner, self.at, self.fault, self.k = GeometricController(vehicle), at, fault, 0
        self.name, self.control_period = "scripted", 0.01

    def reset(self, b):
        self.k = 0

    def act(self, state, traj, t):
        self.k += 1
        if self.k > self.at:
            if self.fault == "nan":
                return CTBR(torch.tensor([float("nan")]), torch.zeros(1, 3))
            if self.fault == "ctrl-c":
                raise KeyboardInterrupt
            if self.fault == "bug":
                raise ZeroDivisionError("division by zero in the controller")
            if self.fault == "flip":
                return CTBR(torch.tensor([0.3]), torch.tensor([[12.0, 0.0, 0.0]]))
        return self.inner.act(state, traj, t)


@pytest.mark.parametrize("fault, reason", [("nan", "non-finite command"), ("ctrl-c", "Ctrl-C"),
                                           ("bug", "ZeroDivisionError"), ("flip", "attitude limit")])
def test_faults_stop_the_motors_and_keep_the_log(tmp_path, vehicle, fault, reason):
    link = SimLink(vehicle)
    stops = []
    orig = link.stop_motors
    link.stop_motors = lambda: (stops.append(link.commands_sent), orig())[1]
    s = fly(link, _Scripted(vehicle, 100, fault), make_trajectory("figure8", "normal"),
            FlyOptions(out_dir=tmp_path, name=fault), SafetyConfig(max_tilt_deg=60.0), {})
    assert not s.result.completed and reason in s.result.reason
    assert len(stops) == 1
    log = read_flight_log(s.log_path)
    assert log.meta["complete"] and reason in log.meta["summary"]["reason"]
    # stopped within the period of the fault: no command was sent after it
    assert stops[0] == len(log) == s.result.steps
    assert len(log) <= 100 + (40 if fault == "flip" else 0)


def test_geofence_breach(tmp_path, vehicle):
    s = fly(SimLink(vehicle), GeometricController(vehicle), make_trajectory("figure8", "normal"),
            FlyOptions(out_dir=tmp_path, name="g"), SafetyConfig(geofence_max=(0.5, 3.0, 2.5)), {})
    assert "geofence breach" in s.result.reason
    assert read_flight_log(s.log_path)["x"].max() <= 0.52


def test_log_reader_errors(tmp_path):
    w = FlightLogWriter(tmp_path / "a.csv", extra_columns=("vbat",))
    row = {c: 1.0 for c in w.columns}
    w.write(row)
    w.write(row)
    w.close()
    text = (tmp_path / "a.csv").read_text()
    (tmp_path / "cut.csv").write_text(text[:-12])  # a crash mid-line
    log = read_flight_log(tmp_path / "cut.csv")
    assert len(log) == 1 and log.meta["truncated_rows"] == 1
    (tmp_path / "nocol.csv").write_text(text.replace("cmd_wz", "cmd_wq"))
    with pytest.raises(InputError, match="missing column 'cmd_wz'"):
        read_flight_log(tmp_path / "nocol.csv")
    lines = text.splitlines()
    lines[1] = lines[1].replace("1.0", "abc", 1)
    (tmp_path / "nan.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match="line 2, column 't'.*not a number"):
        read_flight_log(tmp_path / "nan.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(InputError, match="empty"):
        read_flight_log(tmp_path / "empty.csv")


def test_stop_before_the_first_row_reports_the_reason(tmp_path, vehicle):
    # the start (0, 0, 1) is outside this box: the monitor stops the flight in its first period
    s = fly(SimLink(vehicle), GeometricController(vehicle), make_trajectory("figure8", "normal"),
            FlyOptions(out_dir=tmp_path, name="z"), SafetyConfig(geofence_max=(3.0, 3.0, 0.5)), {})
    assert s.result.steps == 0 and "geofence breach" in s.result.reason
    assert s.metrics is None and s.plot_path is None
    assert s.log_path.is_file() and s.log_path.with_suffix(".yaml").is_file()  # header and sidecar written


def test_battery_check_reads_the_state_voltage(vehicle):
    link = SimLink(vehicle)
    link.connect()
    monitor = SafetyMonitor(SafetyConfig(battery_range=(3.0, 4.4)), 0.01)
    sample = link.read_state()
    sample.extras.pop("vbat")  # the log column is not what safety reads
    monitor.check_state(sample, 0.0)
    bad = StateSample(state=dataclasses.replace(sample.state, vbat=torch.tensor([0.0])), t_host=sample.t_host + 0.01,
                      extras={"vbat": 4.0})
    with pytest.raises(SafetyStop, match=r"implausible battery reading 0.00 V"):
        monitor.check_state(bad, 0.01)


def test_a_stop_signal_in_the_last_period_stops_the_flight(tmp_path, vehicle):
    """A signal that arrives while the last period runs is acted on: the flight is not reported complete."""
    import signal

    from sfdeploy.flight.interrupts import StopSignals

    traj = make_trajectory("figure8", "normal", laps=0.05)
    steps = []

    class SignalsInTheLastPeriod(GeometricController):
        def act(self, state, plan, t):
            steps.append(float(t[0]))
            if len(steps) == int(np.ceil(plan.duration / 0.01 - 1e-9)):
                signal.raise_signal(signal.SIGTERM)
            return super().act(state, plan, t)

    with StopSignals() as stops:
        s = fly(SimLink(vehicle), SignalsInTheLastPeriod(vehicle), traj, FlyOptions(out_dir=tmp_path, name="last"),
                SafetyConfig(), {}, stops=stops)
    n = int(np.ceil(traj.duration / 0.01 - 1e-9))
    assert len(steps) == s.result.steps == n > 10  # the signal came in the last period
    assert not s.result.completed and "SIGTERM" in s.result.reason and s.result.stop_signal == signal.SIGTERM
    assert read_flight_log(s.log_path).meta["summary"]["signals"] == ["SIGTERM"]


class _Recorded(SimLink):
    """The simulator link, noting connect, stop and close in ``calls`` (shared with a controller)."""

    def __init__(self, vehicle, calls, stop_fails=False):
        super().__init__(vehicle)
        self.calls, self.stop_fails = calls, stop_fails

    def connect(self):
        self.calls.append("connect")
        super().connect()

    def stop_motors(self):
        self.calls.append("stop")
        super().stop_motors()
        if self.stop_fails:
            raise RuntimeError("stop failed")

    def close(self):
        self.calls.append("close")


def test_a_link_is_stopped_then_closed_once_however_its_with_block_ends(vehicle):
    calls = []
    with pytest.raises(ZeroDivisionError):
        with _Recorded(vehicle, calls) as link:
            with link:  # nested (the session's and the loop's): the inner exit stops, the outer finds it done
                link.connect()
                link.send(CTBR(torch.tensor([vehicle.weight]), torch.zeros(1, 3)))
                1 / 0
            assert calls == ["connect", "stop", "close"]
    assert calls == ["connect", "stop", "close"]
    with link:  # a new block stops and closes again
        pass
    assert calls[3:] == ["stop", "close"]
    calls.clear()
    with pytest.raises(RuntimeError, match="stop failed"):
        with _Recorded(vehicle, calls, stop_fails=True):
            pass
    assert calls == ["stop", "close"]  # closed although the stop raised


def test_the_policy_warms_up_before_the_link_connects(tmp_path, vehicle):
    calls = []

    class Warming(GeometricController):
        def reset(self, batch_size):
            calls.append("warm-up")
            super().reset(batch_size)

    s = fly(_Recorded(vehicle, calls), Warming(vehicle), make_trajectory("figure8", "normal", laps=0.1),
            FlyOptions(out_dir=tmp_path, name="w", plot=False), SafetyConfig(), {})
    assert s.result.completed and calls == ["warm-up", "connect", "stop", "close"]
