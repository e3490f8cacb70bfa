"""Model check benchmarks and acceptance runs, through the CLI as a user runs it (by hand, ~15 min).

1. Runtime: `sfdeploy model check` on a 60 s log at 500 Hz (wall time of the whole command, and
   the library time it reports).
2. Hidden effects at the CLI defaults (500 Hz, 30 s): for every candidate effect, a log with that
   effect alone (sfdeploy.modelcheck.synth.HIDDEN_EFFECT_EXAMPLES), `model check` against the model
   without it, `model add` of the top candidate: rank, parameter error, held-out error cut.
3. No hidden effect, five seeds: the number of significant candidates.

    python bench/modelcheck.py [--quick] [--runtime-only] [--write]

``--quick`` makes 12 s logs (a smoke run), ``--runtime-only`` does part 1 only; ``--write`` puts the
results into the ``## Model check runtime`` and ``## Model check hidden-effect runs`` sections of
docs/benchmarks.md.
"""

from __future__ import annotations

import datetime
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sfdeploy.modelcheck.candidates import fit_spec, recovery_error
from sfdeploy.modelcheck.synth import HIDDEN_EFFECT_EXAMPLES
from sfdeploy.paths import DEFAULT_VEHICLE
from sfdeploy.vehicle import load_vehicle

DOC = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def sfdeploy(*args: str) -> tuple[str, float, float]:
    """Run a command: (stdout, wall time s, CPU time s of the child)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    p = subprocess.run(["sfdeploy", *args], capture_output=True, text=True)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise SystemExit(f"sfdeploy {' '.join(args)} failed:\n{p.stderr}")
    return p.stdout, wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def write_section(title: str, body: str) -> None:
    """Replace (or append) the ``## title`` section of docs/benchmarks.md."""
    text = DOC.read_text()
    pattern = re.compile(rf"^## {re.escape(title)}\n.*?(?=^## |\Z)", re.S | re.M)
    section = f"## {title}\n{body.rstrip()}\n\n"
    DOC.write_text(pattern.sub(lambda _: section, text) if pattern.search(text) else text.rstrip("\n") + "\n\n" + section)


def spec(effects: dict) -> str:
    """{name: params} -> the --effects spec string."""
    parts = []
    for name, params in effects.items():
        items = [f"{k}={'/'.join(f'{x:g}' for x in v) if isinstance(v, list) else f'{v:g}'}" for k, v in params.items()]
        parts.append(f"{name}:{','.join(items)}" if items else name)
    return ",".join(parts)


def main() -> None:
    quick = "--quick" in sys.argv
    seconds = "12" if quick else "30"
    long_s = "20" if quick else "60"
    vehicle = load_vehicle(DEFAULT_VEHICLE)
    date = datetime.date.today().isoformat()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        # 1. runtime
        log = d / "long.csv"
        sfdeploy("simulate-log", "--effects", "rotor_drag:k_d=2e-6", "--traj", "agile3d", "--seconds", long_s,
                 "--seed", "2", "-o", str(log))
        runs = []
        for _ in range(3):
            load = os.getloadavg()[0]
            out, wall, cpu = sfdeploy("model", "check", str(log), "--json")
            runs.append((wall, cpu, json.loads(out)["elapsed_s"], load))
        wall, cpu, lib, load = min(runs, key=lambda r: r[1])
        runtime = (f"`sfdeploy model check` of a {long_s} s log at 500 Hz ({int(float(long_s) * 500)} rows, "
                   f"`simulate-log --traj agile3d`), whole command including start-up and reading the CSV, "
                   f"best of 3 by CPU time; {date}, 2-core AMD EPYC VM, torch 2.13.0 CPU, one torch thread "
                   f"(the check sets it).\n\n| CPU time (s) | wall time (s) | library part, wall (s) | load average "
                   f"|\n|---|---|---|---|\n| {cpu:.2f} | {wall:.2f} | {lib:.2f} | {load:.1f} |\n\nOn an idle machine "
                   f"the wall time is the CPU time; a load average above 2 means other jobs shared the two cores.")
        print(runtime)
        if "--runtime-only" in sys.argv:
            if "--write" in sys.argv:
                write_section("Model check runtime", runtime)
            return
        # 2. hidden effects
        rows = ["| effect | trajectory | ranked first | parameter error | held-out error cut (residual) |",
                "|---|---|---|---|---|"]
        for effect, (hidden, traj, inputs) in HIDDEN_EFFECT_EXAMPLES.items():
            log = d / f"{effect}.csv"
            sfdeploy("simulate-log", "--effects", spec(hidden), "--traj", traj, "--seconds", seconds, "--seed", "1",
                     "-o", str(log))
            rep = json.loads(sfdeploy("model", "check", str(log), "--inputs", inputs, "--json")[0])
            top = rep["candidates"][0]
            err = recovery_error(fit_spec(effect, vehicle), top["params"].get(effect, {}),
                                 hidden[effect]) if top["name"] == effect else float("nan")
            add = json.loads(sfdeploy("model", "add", rep["top_candidate"] or effect, "--log", str(log),
                                      "--inputs", inputs, "-o", str(d / f"{effect}.yaml"), "--json")[0])
            group = top["main_group"]
            how = "" if inputs == "auto" else f", `--inputs {inputs}`"
            rows.append(f"| {effect} (`{spec(hidden)}`{how}) | {traj} | {'yes' if rep['top_candidate'] == effect else 'no: ' + str(rep['top_candidate'])} "
                        f"| {100 * err:.1f} % | {100 * add['heldout_reduction'][group]:.0f} % ({group}) |")
            print(rows[-1])
        # 3. false positives
        claims = []
        for seed in range(5):
            log = d / f"none{seed}.csv"
            sfdeploy("simulate-log", "--traj", "agile3d", "--seconds", seconds, "--seed", str(seed + 10), "-o", str(log))
            rep = json.loads(sfdeploy("model", "check", str(log), "--json")[0])
            claims.append(sum(c["significant"] for c in rep["candidates"]))
        fp = f"No hidden effect, five seeds (10-14): significant candidates per log {claims}."
        print(fp)
    hidden_text = (f"`simulate-log --seconds {seconds} --seed 1` (500 Hz, sensor noise as on the IMRCLab logs) with one "
                   f"hidden effect, `model check` against the model without it, `model add` of the top candidate; "
                   f"{date}. Parameter error: on the parameters the log can identify "
                   f"(`candidates.recovery_error`).\n\n" + "\n".join(rows) + "\n\n" + fp)
    if "--write" in sys.argv:
        write_section("Model check runtime", runtime)
        write_section("Model check hidden-effect runs", hidden_text)
        print(f"written to {DOC}")


if __name__ == "__main__":
    main()
