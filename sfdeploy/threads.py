"""torch's intra-op thread count, set for a scope by whoever runs the program (the CLI, a benchmark, a trainer).

Library calls never change it: torch's thread count is a setting of the whole process, so a function
that set it would slow down, or speed up, whatever else runs in that process. Small batches (an eval
of ~15 vehicles, a model check of a few 10k samples) run fastest on one thread: more threads only add
synchronisation, 3-10x the work on a busy 2-core machine. The entry points that run them wrap the call
in :func:`torch_threads`.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the body with torch on ``n`` intra-op threads, then restore the previous count."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)
