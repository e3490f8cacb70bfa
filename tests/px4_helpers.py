"""Helpers for the PX4 tests: free UDP ports and ``sfdeploy px4-sim`` / ``sfdeploy fly`` as real processes.

Both processes run under SCHED_FIFO where the OS allows it (radio_helpers.try_realtime, as the README
advises for a busy host), so that other jobs on a shared machine cannot hold up PX4's rate loop or the
100 Hz flight loop; tests wait for what the flight did (its log) rather than for wall-clock time.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from radio_helpers import NOT_STALE_PERIODS, realtime, try_realtime

from sfdeploy.paths import REPO_ROOT

AIR = str(REPO_ROOT / "calibration" / "air.yaml")


def free_udp_port() -> int:
    """A UDP port nobody listens on right now (so tests can run in parallel)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sfdeploy_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "sfdeploy.cli.main", *args]


class Px4SimProcess:
    """``sfdeploy px4-sim --json`` in its own process; its events are collected from stdout as they come."""

    def __init__(self, port: int, *extra: str):
        self.port = port
        self.events: list[dict] = []
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        self.proc = subprocess.Popen(sfdeploy_cmd("px4-sim", "--port", str(port), "--json", *extra),
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                                     preexec_fn=try_realtime)
        self._reader = threading.Thread(target=self._read, daemon=True)
        with realtime():  # events are read (and time-stamped by the tests) as they come
            self._reader.start()
        self.wait_for("px4-sim up", 180.0)  # importing torch takes a minute on an overloaded machine

    def _read(self) -> None:
        for line in self.proc.stdout:
            try:
                self.events.append(json.loads(line))
            except json.JSONDecodeError:
                self.events.append({"t": None, "event": line.rstrip()})

    def texts(self) -> list[str]:
        return [e["event"] for e in list(self.events)]

    def wait_for(self, pattern: str, timeout: float) -> dict:
        """The first event matching the regular expression ``pattern``, waiting up to ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for e in list(self.events):
                if re.search(pattern, e["event"]):
                    return e
            if self.proc.poll() is not None:
                raise AssertionError(f"px4-sim exited ({self.proc.returncode}): {self.texts()[-5:]}")
            time.sleep(0.02)
        raise AssertionError(f"no px4-sim event {pattern!r} within {timeout} s; events: {self.texts()}")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(2.0)


def export_air_bundle(out: Path) -> Path:
    """The released SimpleFlight policy exported for the Air (retargeted by mass: no Air policy is trained here)."""
    from sfdeploy.cli.main import main

    assert main(["export", str(REPO_ROOT / "policies" / "simpleflight_released"), "--platform", "air", "--retarget",
                 "-o", str(out), "--json"]) == 0
    return out


def start_fly(port: int, bundle: Path, out: Path, name: str, *extra: str) -> subprocess.Popen:
    """``sfdeploy fly --policy BUNDLE`` over the PX4 link (vehicle from the bundle), in its own process; the
    stale-state limit is NOT_STALE_PERIODS so that a stalled vCPU does not stop the flight before its fault."""
    args = ("fly", "--link", f"mavlink:udpin:127.0.0.1:{port}", "--policy", str(bundle), "--traj", "figure8",
            "--laps", "1", "--no-plot", "--stale-periods", str(NOT_STALE_PERIODS), "-o", str(out), "--name", name,
            *extra)
    return subprocess.Popen(sfdeploy_cmd(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1", "COLUMNS": "400"}, preexec_fn=try_realtime)


def logged_height(csv: Path) -> float:
    """The altitude z (m) of the last complete row of a flight log being written (nan before the first)."""
    try:
        lines = csv.read_text().split("\n")
    except FileNotFoundError:
        return float("nan")
    if len(lines) < 3:  # header, a row, and the newline that completes it
        return float("nan")
    return float(lines[-2].split(",")[lines[0].split(",").index("z")])


def wait_until_up(fly_proc: subprocess.Popen, csv: Path, height: float = 0.5, timeout: float = 180.0) -> None:
    """Wait until the log of the flight ``fly_proc`` is writing shows it ``height`` m up (the log is flushed
    every row: the flight's own time, however long a busy machine takes to start it); if it never gets
    there, kill it and fail with what it printed."""
    deadline = time.monotonic() + timeout
    while fly_proc.poll() is None and time.monotonic() < deadline:
        if logged_height(csv) >= height:
            return
        time.sleep(0.02)
    fly_proc.kill()
    raise AssertionError(f"the flight did not reach {height} m (log at {logged_height(csv)} m); "
                         f"fly said: {fly_proc.communicate()}")
