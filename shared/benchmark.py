"""What every stage benchmark of ``mobman bench`` shares: timing, one result row, its JSON line.

A stage module (``sim/bench.py``, ``services/<name>/bench.py``) runs as a process,
``python -m <module> [--quick]``, and prints one JSON object per line, each a ``Row``. Each
stage lives in the package it measures, so ``shared/`` (the command) imports no service.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

ROW_PREFIX = "BENCH "  # a stage's stdout line that carries a row (anything else is a stage's own chatter)


class Row(NamedTuple):
    """One line of the table.

    Attributes:
        stage: what was measured ("arm tick").
        p50_us, p99_us: median and 99th percentile [µs]; None when not measured (see note).
        n: samples.
        floor: the row this one is compared with (its stage name), or "" for a floor or a lone figure.
        note: what the figure is, or why it is missing ("not installed").
    """

    stage: str
    p50_us: float | None
    p99_us: float | None
    n: int
    floor: str = ""
    note: str = ""


def time_calls(fn: Callable[[int], object], n: int, warmup: int = 10) -> list[float]:
    """Wall seconds of ``fn(k)`` for k = 0..n-1 after ``warmup`` untimed calls."""
    for k in range(warmup):
        fn(k)
    out = []
    for k in range(n):
        t0 = time.perf_counter()
        fn(k)
        out.append(time.perf_counter() - t0)
    return out


def row(stage: str, seconds, floor: str = "", note: str = "") -> Row:
    """A row from wall seconds per call."""
    us = np.asarray(seconds, dtype=float) * 1e6
    if us.size == 0:
        return Row(stage, None, None, 0, floor, note or "no samples")
    return Row(stage, float(np.median(us)), float(np.percentile(us, 99)), int(us.size), floor, note)


def missing(stage: str, note: str, floor: str = "") -> Row:
    return Row(stage, None, None, 0, floor, note)


def emit(r: Row) -> None:
    print(ROW_PREFIX + json.dumps(r._asdict()), flush=True)


def parse_rows(text: str) -> list[Row]:
    """The rows of a stage process's stdout."""
    return [Row(**json.loads(line[len(ROW_PREFIX):])) for line in text.splitlines() if line.startswith(ROW_PREFIX)]


def stage_main(run: Callable[[bool], list[Row]], argv: list[str] | None = None) -> int:
    """The entry point of a stage module: ``--quick`` for fewer samples; rows on stdout."""
    parser = argparse.ArgumentParser(description="one stage of mobman bench (rows as JSON lines)")
    parser.add_argument("--quick", action="store_true", help="fewer samples")
    args = parser.parse_args(argv)
    for r in run(args.quick):
        emit(r)
    sys.stdout.flush()
    return 0
