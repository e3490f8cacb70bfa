"""Helpers for the PX4 tests: free UDP ports and ``sfdeploy px4-sim`` / ``sfdeploy fly`` as real processes."""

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
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.wait_for("px4-sim up", 60.0)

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
    stale-state limit is 10 periods so that a busy 2-core machine does not stop the flight before its fault."""
    args = ("fly", "--link", f"mavlink:udpin:127.0.0.1:{port}", "--policy", str(bundle), "--traj", "figure8",
            "--laps", "1", "--no-plot", "--stale-periods", "10", "-o", str(out), "--name", name, *extra)
    return subprocess.Popen(sfdeploy_cmd(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1", "COLUMNS": "400"})
