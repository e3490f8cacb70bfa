"""Every way an operator ends `sfdeploy fly` stops the vehicle and completes the log.

SIGINT (Ctrl-C), a second Ctrl-C while the vehicle is being stopped, SIGTERM and SIGHUP, sent to
`sfdeploy fly` running as a real process mid-flight, on both links: the Crazyflie link over cflib (UDP)
against the simulated Crazyflie of `sfdeploy sim-server` (in a forked process that the test can question),
the MAVLink link against `sfdeploy px4-sim`. Each test asserts the exit code (128 + the signal), that the
stop left within about one control period of the signal (the sidecar's ``stop_after_signal_s``), that it
reached the peer (the simulated Crazyflie's stop event and motors off; px4-sim's LAND), and that the log
is complete. Each flight is a second or two of take-off.
"""

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from px4_helpers import AIR, Px4SimProcess, free_udp_port, sfdeploy_cmd, start_fly, wait_until_up
from radio_helpers import NOT_STALE_PERIODS, PeerProcess, try_realtime

from sfdeploy.errors import InputError
from sfdeploy.flight.interrupts import OperatorStop, StopSignals
from sfdeploy.flight.safety import SafetyConfig
from sfdeploy.flight.session import FlyOptions, fly
from sfdeploy.logs import read_flight_log
from sfdeploy.px4.link import Px4Link
from sfdeploy.trajectories import Trajectory, make_trajectory

pytestmark = pytest.mark.realtime  # wall-clock real time (pyproject's markers)

PERIOD = 0.01
CASES = {"SIGINT": (signal.SIGINT,), "double SIGINT": (signal.SIGINT, signal.SIGINT),
         "SIGTERM": (signal.SIGTERM,), "SIGHUP": (signal.SIGHUP,)}
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "COLUMNS": "400"}


def _rows(csv: Path) -> int:
    try:
        return max(0, csv.read_text().count("\n") - 1)
    except FileNotFoundError:
        return 0


def _signal(proc: subprocess.Popen, signums: tuple[int, ...]) -> None:
    """Send the signals 20 ms apart (a second Ctrl-C lands while the vehicle is being stopped)."""
    for i, s in enumerate(signums):
        if i:
            time.sleep(0.02)
        proc.send_signal(s)


def _assert_complete_log(csv: Path, signums: tuple[int, ...], reason: str) -> dict:
    log = read_flight_log(csv)
    meta = log.meta
    assert meta["complete"] and meta["rows"] == len(log) > 0, meta
    summary = meta["summary"]
    assert summary["reason"] == reason, summary
    assert summary["signals"] == [signal.Signals(s).name for s in signums], summary
    # the loop polls the signal at the start of every period: the stop goes out within about one period
    assert 0.0 <= summary["stop_after_signal_s"] < 2 * PERIOD + 0.01, summary
    return meta


def _reason(signum: int) -> str:
    return "Ctrl-C: stopped by the operator" if signum == signal.SIGINT else \
        f"{signal.Signals(signum).name}: stopped by the operator"


# -- Crazyflie: cflib over UDP against the simulated Crazyflie that `sfdeploy sim-server` serves ------------
@pytest.fixture
def peer(vehicle):
    """The sim-server's simulated Crazyflie in a forked process (rate loop 100 Hz: a fifth of the CPU), so that
    the test can ask it when the stop arrived."""
    p = PeerProcess(vehicle, rate_hz=100.0)
    yield p
    p.stop()


@pytest.mark.parametrize("case", CASES)
def test_crazyflie_signal_mid_flight_stops_and_completes_the_log(case, peer, tmp_path):
    signums = CASES[case]
    csv = tmp_path / "sig" / "flight.csv"
    # a generous stale-state limit: this test is about the signal, on a busy 2-core machine
    fly = subprocess.Popen(sfdeploy_cmd("fly", "--link", peer.uri, "--laps", "1", "--no-plot",
                                        "--stale-periods", str(NOT_STALE_PERIODS), "-o", str(tmp_path),
                                        "--name", "sig"),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=try_realtime,
                           env={**ENV, "SFDEPLOY_CACHE": str(tmp_path / "cache")})
    deadline = time.monotonic() + 180  # starting Python and torch takes a minute on an overloaded machine
    while _rows(csv) < 80 and fly.poll() is None and time.monotonic() < deadline:  # 0.8 s into the take-off
        time.sleep(0.01)
    assert fly.poll() is None, fly.communicate()
    sent_at = time.time()
    _signal(fly, signums)
    out, err = fly.communicate(timeout=60)
    seen = peer.report()
    assert fly.returncode == 128 + signums[0], (out, err)
    assert f"flight stopped: {_reason(signums[0])}" in out, out
    _assert_complete_log(csv, signums, _reason(signums[0]))
    assert seen.event_time("takeoff") is not None  # it was flying
    stop_at = seen.event_time("stop")  # the stop setpoint reached the simulated Crazyflie...
    assert stop_at is not None and 0.0 < stop_at - sent_at < 0.2, seen.events
    assert seen.event_time("notify_stop") is not None and seen.motors_max == 0.0  # ...and its motors are off


# -- PX4: MAVLink against `sfdeploy px4-sim` ---------------------------------------------------------------
@pytest.fixture(scope="module")
def px4_sim():
    """One px4-sim for the module (rate loop 100 Hz); every test leaves it disarmed on the ground."""
    sim = Px4SimProcess(free_udp_port(), "--rate-hz", "100")
    yield sim
    sim.stop()


def _wait_event(sim: Px4SimProcess, pattern: str, since: int, timeout: float) -> int:
    """Index of the first px4-sim event from ``since`` on matching ``pattern``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        events = list(sim.events)
        for i in range(since, len(events)):
            if re.search(pattern, events[i]["event"]):
                return i
        time.sleep(0.02)
    raise AssertionError(f"no px4-sim event {pattern!r} within {timeout} s: {sim.texts()[since:]}")


@pytest.mark.parametrize("case", CASES)
def test_px4_signal_mid_flight_lands_and_completes_the_log(case, px4_sim, air_bundle, tmp_path):
    signums = CASES[case]
    start = len(px4_sim.events)
    fly = start_fly(px4_sim.port, air_bundle, tmp_path, "sig")
    try:
        took_off = _wait_event(px4_sim, "^Takeoff detected", start, 180)
    except AssertionError:
        fly.kill()
        raise AssertionError(f"no take-off; fly said: {fly.communicate()}") from None
    wait_until_up(fly, tmp_path / "sig" / "flight.csv")
    _signal(fly, signums)
    out, err = fly.communicate(timeout=60)
    assert fly.returncode == 128 + signums[0], (out, err)
    assert f"flight stopped: {_reason(signums[0])}" in out, out
    assert "LAND requested: ACCEPTED" in err, err
    _wait_event(px4_sim, r"^mode LAND$", took_off, 2.0)  # the stop reached PX4
    _wait_event(px4_sim, "^Disarmed", took_off, 15.0)  # and PX4 is down and disarmed (ready for the next test)
    meta = _assert_complete_log(tmp_path / "sig" / "flight.csv", signums, _reason(signums[0]))
    assert meta["link"]["name"] == "px4"


# -- work after arming is inside the stop guarantee (in-process simulated PX4) ------------------------------
@pytest.fixture
def px4_peer():
    from sfdeploy.px4.sim_peer import Px4SimPeer
    from sfdeploy.vehicle import load_vehicle

    air = load_vehicle(AIR)
    port = free_udp_port()
    p = Px4SimPeer(air, f"udpout:127.0.0.1:{port}")
    p.start()
    yield p, port, air
    p.stop()


def test_a_zero_control_period_is_refused_before_px4_is_armed(px4_peer, tmp_path):
    from sfdeploy.control import GeometricController

    p, port, air = px4_peer
    link = Px4Link(f"udpin:127.0.0.1:{port}", air)
    with pytest.raises(InputError, match="control period 0.0 s is not a positive number"):
        fly(link, GeometricController(air, control_period=0.0), make_trajectory("figure8", "normal", laps=1),
            FlyOptions(out_dir=tmp_path, name="zero", plot=False), SafetyConfig(), {})
    time.sleep(0.3)
    assert not any("Armed" in text or "heartbeat from" in text for _, text in p.events), p.events


class _RefusesLongQueries(Trajectory):
    """figure8, except that asking for more than 100 positions at once fails (the loop's table of references)."""

    def __init__(self):
        self.inner = make_trajectory("figure8", "normal", laps=1)
        self.batch_size, self.duration, self.lap_time, self.name = 1, self.inner.duration, self.inner.lap_time, "bad"

    def position(self, t):
        if t.numel() > 100:
            raise RuntimeError("the reference table does not fit")
        return self.inner.position(t)


def test_a_failure_computing_the_plan_after_arming_disarms_px4(px4_peer, tmp_path):
    from sfdeploy.control import GeometricController

    p, port, air = px4_peer
    link = Px4Link(f"udpin:127.0.0.1:{port}", air)
    s = fly(link, GeometricController(air), _RefusesLongQueries(), FlyOptions(out_dir=tmp_path, name="bad", plot=False),
            SafetyConfig(), {})
    assert s.result.steps == 0 and "the reference table does not fit" in s.result.reason
    texts = [text for _, text in p.events]
    assert any(t.startswith("Armed by external command") for t in texts), texts  # it was armed...
    assert link.stop_report == ["on the ground: zero thrust 0.5 s, disarm ACCEPTED"]  # ...and disarmed at once
    assert not p.status()["armed"] and "Disarmed by external command" in texts
    side = yaml.safe_load((tmp_path / "bad" / "flight.yaml").read_text())
    assert side["complete"] and "the reference table does not fit" in side["summary"]["reason"]


# -- the signal handling itself (in this process) ----------------------------------------------------------
def test_first_signal_raises_later_ones_are_only_counted():
    with StopSignals() as stops:
        with pytest.raises(OperatorStop) as e:
            signal.raise_signal(signal.SIGTERM)
            time.sleep(1.0)  # (the handler raises before this ends)
        assert e.value.signum == signal.SIGTERM and e.value.exit_code == 143
        signal.raise_signal(signal.SIGINT)  # a second signal while stopping: recorded, not raised
        signal.raise_signal(signal.SIGHUP)
        assert [s for s, _ in stops.received] == [signal.SIGTERM, signal.SIGINT, signal.SIGHUP]
        with pytest.raises(OperatorStop):
            stops.check()
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the previous handlers are back


def test_while_the_loop_runs_a_signal_is_polled_not_raised():
    with StopSignals() as stops:
        stops.hold()
        signal.raise_signal(signal.SIGHUP)
        assert stops.received and stops.received[0][0] == signal.SIGHUP
        with pytest.raises(OperatorStop) as e:
            stops.check()
        assert e.value.exit_code == 129


# -- the simulated peers stop on a signal too ------------------------------------------------------------
def _ignore_sigint() -> None:
    """What a shell does to a background job: SIGINT ignored (Python then leaves it ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.parametrize("server, signum, stopped", [
    ("sim-server", signal.SIGINT, "sim-server: stopped"), ("sim-server", signal.SIGTERM, "sim-server: stopped"),
    ("px4-sim", signal.SIGINT, "px4-sim stopped"), ("px4-sim", signal.SIGTERM, "px4-sim stopped")])
def test_a_simulated_peer_started_in_the_background_stops_on_sigint_and_sigterm(server, signum, stopped):
    """A peer started with SIGINT ignored (`sfdeploy sim-server &` in a script) still stops cleanly on SIGINT and
    on SIGTERM: its summary line, exit 0, within 10 s (a peer that ignored them was left running, at real-time
    priority, under every later test)."""
    args = ("--port", str(free_udp_port())) + (("--quiet",) if server == "sim-server" else ("--json",))
    proc = subprocess.Popen(sfdeploy_cmd(server, *args), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=ENV, preexec_fn=_ignore_sigint)
    try:
        assert proc.stdout.readline()  # it is up: its first line
        proc.send_signal(signum)
        out, _ = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0 and stopped in out, out
