"""docs/tutorial.md runs as written: every ```bash block is a command, the ```text block after it its output.

The commands run in order in an empty folder (as the page says), in-process through
``sfdeploy.cli.main.main``; each must succeed and print what the page shows (after replacing the
folder's absolute path): the words, the rankings and the counts exactly, the numbers within the
tolerances of ``RULES`` (tests/printed.py), since no two CPUs or BLAS builds print the same last
digits of a fit. Regenerate the page's outputs and figures with ``python tests/test_tutorial.py
--write`` after changing a command or the code behind it.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import shutil
import sys
import tempfile
from pathlib import Path

from printed import Rules, Tolerance, differences

REPO = Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "tutorial.md"
BLOCK = re.compile(r"```bash\n(?P<cmd>.*?)\n```\n\n```text\n(?P<out>.*?)```", re.S)
FIGURES = {"flights/tutorial/path.png": "docs/img/tutorial_fly_path.png"}  # figures written outside docs/img
WIDTH = "120"
RULES = Rules(
    numbers=Tolerance(rel=0.02),  # fitted values, their uncertainties, RMS errors: 2 % beyond the printed rounding
    columns={
        "p": Tolerance(abs=1e-3),  # p-values: near 0 only the verdict matters (column sig., compared exactly)
        "ΔBIC": Tolerance(rel=0.02, abs=1.0),
        "cut": Tolerance(abs=1.0), "explained": Tolerance(abs=1.0), "change": Tolerance(abs=1.0),  # percent points
        # fly's errors (m) of one simulated flight: a mean to 1 mm, the largest to 5 mm
        "MED x-y": Tolerance(abs=1e-3), "MED 3-D": Tolerance(abs=1e-3), "z mean": Tolerance(abs=1e-3),
        "max x-y": Tolerance(abs=5e-3),
    },
    names=frozenset({"#", "effect", "sig.", "axis", "unit", "residual"}),
)


def commands(text: str) -> list[tuple[str, str]]:
    """(command, shown output) pairs of the page, in order."""
    return [(m["cmd"].strip(), m["out"]) for m in BLOCK.finditer(text)]


def _reference_path(cmd: str) -> str:
    """Commands name ../shared/reference; a clone without it uses the copy in tests/data."""
    from sfdeploy.paths import REFERENCE_DIR

    shared = REPO.parent / "shared" / "reference"
    return cmd if shared.is_dir() else cmd.replace("../shared/reference", str(REFERENCE_DIR))


def run(cmd: str, cwd: Path) -> tuple[int, str]:
    """Run one ``sfdeploy ...`` command in ``cwd``; (exit code, output with ``cwd`` made relative)."""
    from sfdeploy.cli.main import main

    argv = shlex.split(_reference_path(cmd))
    assert argv[0] == "sfdeploy", cmd
    out = io.StringIO()
    old_cwd, old_cols = Path.cwd(), os.environ.get("COLUMNS")
    os.chdir(cwd)
    os.environ["COLUMNS"] = WIDTH
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            code = main(argv[1:])
    finally:
        os.chdir(old_cwd)
        if old_cols is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old_cols
    from sfdeploy.paths import REFERENCE_DIR

    text = out.getvalue().replace(f"{cwd}/", "").replace(str(REFERENCE_DIR), "../shared/reference")
    return code, "\n".join(line.rstrip() for line in text.splitlines()) + "\n"


def test_tutorial_commands_run_and_print_what_the_page_shows(tmp_path):
    steps = commands(PAGE.read_text())
    assert len(steps) >= 6 and any(c.startswith("sfdeploy fly") for c, _ in steps)
    for cmd, shown in steps:
        code, out = run(cmd, tmp_path)
        assert code == 0, f"{cmd}\n{out}"
        problems = differences(shown, out, RULES)
        assert not problems, (f"docs/tutorial.md is out of date for `{cmd}`: regenerate it with "
                              f"`python tests/test_tutorial.py --write`\n" + "\n".join(problems[:20])
                              + f"\n--- page\n{shown}--- now\n{out}")
    figures = re.findall(r"\]\((img/[^)]+\.png)\)", PAGE.read_text())
    assert figures and all((REPO / "docs" / f).is_file() for f in figures)


def write() -> None:
    """Run the page's commands and write their outputs and figures into docs/."""
    text = PAGE.read_text()
    with tempfile.TemporaryDirectory() as tmp:
        cwd = Path(tmp)
        for cmd, shown in commands(text):
            code, out = run(cmd, cwd)
            if code != 0:
                raise SystemExit(f"failed ({code}): {cmd}\n{out}")
            text = text.replace(f"```bash\n{cmd}\n```\n\n```text\n{shown}```", f"```bash\n{cmd}\n```\n\n```text\n{out}```", 1)
            print(f"ran: {cmd}")
        img = REPO / "docs" / "img"
        img.mkdir(exist_ok=True)
        for f in (cwd / "docs" / "img").glob("*.png"):
            shutil.copy(f, img / f.name)
        for src, dst in FIGURES.items():
            if (cwd / src).is_file():
                shutil.copy(cwd / src, REPO / dst)
    PAGE.write_text(text)


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        raise SystemExit("usage: python tests/test_tutorial.py --write")
    import torch

    torch.set_num_threads(1)
    write()
