"""Helpers shared by the hand-run benchmarks (not a benchmark itself).

The benchmark scripts import this as ``_common``: ``benchmarks/`` is on ``sys.path``
when one of them is run as ``python benchmarks/bench_<topic>.py``.
"""

from __future__ import annotations

import os
import sys
import time


def best_of(repeat, function):
    """Run ``function()`` ``repeat`` times; the shortest wall time and the last result.

    Parameters
    ----------
    repeat : int
        Number of runs (at least 1).
    function : callable
        Called without arguments.

    Returns
    -------
    seconds : float
        Minimum over the runs of the ``time.perf_counter`` wall time.
    result : object
        What the last call returned.

    Examples
    --------
    >>> seconds, value = best_of(2, lambda: 6 * 7)
    >>> value, seconds >= 0.0
    (42, True)
    """
    times, result = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return min(times), result


def load_average() -> str:
    """The 1, 5 and 15 minute load averages as text (the machine is shared: print it with every figure)."""
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


class Report:
    """Lines printed as they come and saved together at the end (``benchmarks/results/<topic>.txt``).

    Examples
    --------
    >>> say = Report()
    >>> say("volume 1.0 mm^3")
    volume 1.0 mm^3
    >>> say.lines
    ['volume 1.0 mm^3']
    """

    def __init__(self):
        self.lines = []

    def __call__(self, text=""):
        print(text, flush=True)
        self.lines.append(text)

    def save(self, path):
        """Write every line to ``path`` (its folder is created)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("\n".join(self.lines) + "\n")


def cartpipe_command(*arguments):
    """The command line running ``cartpipe`` with this interpreter (no reliance on PATH)."""
    return [sys.executable, "-m", "cartpipe", *arguments]
