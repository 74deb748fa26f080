"""Conditions shared by the benchmark scripts: quiet or busy machine, default or one thread.

``--busy N`` starts N background processes that spin (``while True: pass``) during the
busy rounds and stops them after; with N = 0 only the quiet conditions run. Every
condition is measured in each round, one after the other, so slow drifts of the machine's
load hit them alike; a figure is the best of its rounds. "one thread" is ``threads=1``
(every kernel on the calling thread, as ``NUMBA_NUM_THREADS=1``).
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator

import numba

from subsearch_env import threads as sst

SPIN = "while True: pass"


@contextlib.contextmanager
def spinning(n: int) -> Iterator[None]:
    """n processes keeping n cores busy for the duration of the block."""
    procs = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(n)]
    try:
        if procs:
            time.sleep(0.2)  # let them start spinning
        yield
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def conditions(busy: int) -> list[tuple[str, int, int | None]]:
    """(label, spinning processes, threads) of every condition measured."""
    out = [("quiet", 0, None), ("quiet 1 thread", 0, 1)]
    if busy:
        out += [(f"busy {busy}", busy, None), (f"busy {busy}, 1 thread", busy, 1)]
    return out


def measure(
    cases: dict[str, Callable[[int | None], float]], busy: int, rounds: int
) -> tuple[dict[str, dict[str, float]], dict[str, list[float]]]:
    """Best rate of every case under every condition, and the 1-minute load average seen
    at the start of each condition (the machine's load besides this script).

    ``cases[name](threads)`` returns a rate (higher is better)."""
    conds = conditions(busy)
    best = {label: dict.fromkeys(cases, 0.0) for label, _, _ in conds}
    loads: dict[str, list[float]] = {label: [] for label, _, _ in conds}
    for _ in range(rounds):
        for label, n, th in conds:
            loads[label].append(os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0)
            with spinning(n):
                for name, run in cases.items():
                    best[label][name] = max(best[label][name], run(th))
    return best, loads


def header(busy: int, loads: dict[str, list[float]]) -> str:
    info = sst.info()
    cores = os.cpu_count()
    span = ", ".join(f"{k} {min(v):.2f}-{max(v):.2f}" for k, v in loads.items() if v)
    return (
        f"{cores} cores, numba threads {numba.config.NUMBA_NUM_THREADS}, threading layer "
        f"{info['layer']}, SUBSEARCH_THREADS={info['SUBSEARCH_THREADS']}; busy = {busy} "
        f"spinning process(es)\n1-min load average at the start of each condition: {span}"
    )


def _num(v: float) -> str:
    return f"{v:>14,.0f}" if v >= 1000 else f"{v:>14.2f}"


def table(rows: list[tuple[str, dict[str, float], str]], busy: int) -> str:
    """Rows (label, {condition: rate}, unit) side by side, with the issue's two checks:
    quiet default / quiet one thread (>= 1) and busy default / quiet one thread (>= 0.8),
    and busy default / busy one thread: the threads' own effect under the same load (a
    collapse shows there first when other processes load the machine as well)."""
    conds = [c for c, _, _ in conditions(busy)]
    width = max(len(r[0]) for r in rows)
    head = f"{'':{width}}  " + "  ".join(f"{c:>20}" for c in conds) + "   quiet/1t"
    if busy:
        head += "   busy/quiet-1t   busy/busy-1t"
    lines = [head]
    for label, fig, unit in rows:
        line = f"{label:{width}}  " + "  ".join(f"{_num(fig[c])} {unit:>5}" for c in conds)
        ref = fig["quiet 1 thread"]
        line += f"   {fig['quiet'] / ref:8.2f}"
        if busy:
            line += f"   {fig[conds[2]] / ref:14.2f}   {fig[conds[2]] / fig[conds[3]]:12.2f}"
        lines.append(line)
    return "\n".join(lines)
