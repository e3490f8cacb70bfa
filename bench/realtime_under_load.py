"""The real-time tests (marker ``realtime``: cflib over UDP, MAVLink, signals) N times beside a busy loop per core.

Issue 11's acceptance run: while one Python busy loop per core (normal scheduler, nice 0) keeps the machine
saturated, run ``python -m pytest -q -m realtime`` ``--runs`` times in a row and count the runs and the tests
that failed. Prints one line per run (passed, failed, seconds, load average, the longest stall a SCHED_FIFO 20
thread saw and the vCPUs' steal time) and, with ``--write``, the section "Real-time tests under load" of
docs/benchmarks.md.

    python bench/realtime_under_load.py --runs 10 --write
    python bench/realtime_under_load.py --runs 1 -- tests/test_px4_link.py   # pytest arguments after --
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

from benchdoc import machine_line, steal_s, write_section

ROOT = Path(__file__).resolve().parents[1]


def _busy() -> None:
    while True:
        pass


class StallMonitor(threading.Thread):
    """Sleeps ``tick`` s at a time under SCHED_FIFO 20 (above the tests' 10, where permitted) and keeps the
    longest time between two wake-ups since :meth:`take`: how long the machine held a real-time thread back."""

    def __init__(self, tick: float = 0.002):
        super().__init__(name="stall-monitor", daemon=True)
        self.tick = tick
        self.longest = 0.0
        self.realtime = False

    def run(self) -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))  # this thread only
            self.realtime = True
        except (PermissionError, AttributeError, OSError):
            pass
        last = time.perf_counter()
        while True:
            time.sleep(self.tick)
            now = time.perf_counter()
            self.longest = max(self.longest, now - last)
            last = now

    def take(self) -> float:
        """The longest gap (s) since the last call."""
        longest, self.longest = self.longest, 0.0
        return longest


def _run_tests(pytest_args: list[str], keep: Path) -> tuple[int, int, list[str], float]:
    """One pytest run, its output kept in ``keep``: (passed, failed, names of the failed tests, seconds)."""
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-m", "realtime", "-p", "no:cacheprovider",
                          *pytest_args], cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    keep.write_text(out.stdout + out.stderr)
    tail = out.stdout[-4000:]
    passed = int(m.group(1)) if (m := re.search(r"(\d+) passed", tail)) else 0
    failed = sum(int(x) for x in re.findall(r"(\d+) (?:failed|error)", tail))
    names = re.findall(r"^(?:FAILED|ERROR) (\S+)", out.stdout, flags=re.M)
    return passed, failed, names, wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--busy", type=int, default=os.cpu_count(), help="busy-loop processes (default: one per core)")
    ap.add_argument("--write", action="store_true", help="write the section of docs/benchmarks.md")
    ap.add_argument("--keep", default="realtime_under_load", help="folder for each run's pytest output")
    ap.add_argument("pytest_args", nargs="*", help="after --: test files or -k expressions")
    args = ap.parse_args()
    started = machine_line(threads=1)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    loops = [multiprocessing.Process(target=_busy, daemon=True) for _ in range(args.busy)]
    for p in loops:
        p.start()
    keep = Path(args.keep)
    keep.mkdir(parents=True, exist_ok=True)
    monitor = StallMonitor()
    monitor.start()
    rows, failed_runs = [], 0
    try:
        for i in range(args.runs):
            monitor.take()
            steal0 = steal_s()
            passed, failed, names, wall = _run_tests(args.pytest_args, keep / f"run{i + 1}.txt")
            load, stall, steal = os.getloadavg()[0], monitor.take(), steal_s() - steal0
            failed_runs += failed > 0
            line = (f"run {i + 1}: {passed} passed, {failed} failed in {wall:.0f} s, load {load:.1f}, "
                    f"longest stall {1e3 * stall:.0f} ms, steal {steal:.2f} s")
            print(line + (f" ({', '.join(names)})" if names else ""), flush=True)
            rows.append(f"| {i + 1} | {passed} | {failed} | {wall:.0f} | {load:.1f} | {1e3 * stall:.0f} | {steal:.2f} "
                        f"| {', '.join(names) or '-'} |")
    finally:
        for p in loops:
            p.kill()
    summary = f"{failed_runs} of {args.runs} runs had a failure"
    print(summary)
    if args.write:
        body = "\n".join([
            "## Real-time tests under load", "",
            f"`python bench/realtime_under_load.py --runs {args.runs} --write` at {commit}: "
            f"`python -m pytest -q -m realtime` {args.runs} times in a row beside {args.busy} Python busy loops "
            f"(nice 0, one per core). {started}; the load column is the 1-minute load average after each run; "
            f"stall: the longest time between two wake-ups of a thread sleeping 2 ms at a time "
            f"({'SCHED_FIFO 20' if monitor.realtime else 'normal scheduler'}); steal: the time the hypervisor ran "
            f"other work on the vCPUs during the run.",
            "", "| run | passed | failed | s | load | stall ms | steal s | failed tests |",
            "|---|---|---|---|---|---|---|---|", *rows, "",
            f"**{summary}.**"])
        write_section("## Real-time tests under load", body)


if __name__ == "__main__":
    main()
