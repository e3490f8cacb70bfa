"""Shared by the bench scripts: the machine line and rewriting one section of docs/benchmarks.md."""

from __future__ import annotations

import datetime
import os
import platform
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
