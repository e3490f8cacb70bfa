"""Shared by the bench scripts: the machine line and rewriting one section of docs/benchmarks.md."""

from __future__ import annotations

import datetime
import os
import platform
import time
from pathlib import Path

import torch

DOC = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def cpu_name() -> str:
    """The CPU model from /proc/cpuinfo (the platform's processor string elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def machine_line(threads: int) -> str:
    """'<date>, <n>-core <cpu>, torch <version> CPU, <threads> thread(s), load average <x>' for a section."""
    load = os.getloadavg()[0]
    return (f"{datetime.date.today().isoformat()}, {os.cpu_count()}-core {cpu_name()}, torch {torch.__version__}, "
            f"{threads} thread{'s' if threads != 1 else ''}, load average {load:.1f} when it started")


BUSY_CORES = 0.25
"""Other processes taking more than this many cores during a measurement make it 'busy' in the tables."""


def _cpu_s() -> tuple[float, ...]:
    """The machine's CPU seconds since boot, summed over CPUs, from /proc/stat's first line: (user, nice,
    system, idle, iowait, irq, softirq, steal). Raises OSError where /proc/stat is missing."""
    fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9]
    return tuple(int(x) / os.sysconf("SC_CLK_TCK") for x in fields)


def _busy_cpu_s() -> float:
    """CPU seconds all processes have spent busy since boot (user, nice, system, irq, softirq, steal)."""
    user, nice, system, _idle, _iowait, irq, softirq, steal = _cpu_s()
    return user + nice + system + irq + softirq + steal


def steal_s() -> float:
    """Seconds the hypervisor has run other work on this machine's vCPUs since boot (/proc/stat steal,
    summed over vCPUs); nan where /proc/stat is missing."""
    try:
        return _cpu_s()[7]
    except OSError:
        return float("nan")


class OtherLoad:
    """The CPU other processes took while a block ran, in cores (busy CPU time of the machine minus this
    process's own, per wall-clock second); nan where /proc/stat is missing::

        with OtherLoad() as load:
            work()
        load.cores
    """

    def __enter__(self) -> "OtherLoad":
        self.cores = float("nan")
        try:
            self._busy = _busy_cpu_s()
        except (OSError, ValueError):
            self._busy = None
        self._own, self._wall = time.process_time(), time.perf_counter()
        return self

    def __exit__(self, *exc) -> None:
        wall = time.perf_counter() - self._wall
        if self._busy is not None and wall > 0:
            others = _busy_cpu_s() - self._busy - (time.process_time() - self._own)
            self.cores = max(0.0, others / wall)

    @property
    def busy(self) -> bool:
        return self.cores > BUSY_CORES


def write_section(section: str, body: str) -> Path:
    """Replace the ``section`` ("## Title") of docs/benchmarks.md with ``body`` (which starts with it), or append
    it; other sections stay as they are."""
    text = DOC.read_text() if DOC.exists() else "# Benchmarks\n"
    start = text.find(section + "\n")
    if start < 0:
        DOC.write_text(text.rstrip("\n") + "\n\n" + body.rstrip("\n") + "\n")
        return DOC
    end = text.find("\n## ", start + len(section))
    DOC.write_text(text[:start] + body.rstrip("\n") + "\n" + (text[end:] if end >= 0 else ""))
    return DOC
