"""How long this process loses the CPU: the stall probe of the real-time benchmark.

A deadline holds only if the process runs when it is due. On a shared or virtual machine the scheduler (the
hypervisor's, or the kernel's for another task) can take the CPU away for a tick or more at a time, whatever the
code does; a real-time budget must keep such a stall in hand (:data:`experts.deadline.LATE_RESERVE`). The probe
measures it the simple way: a loop that only reads the clock, where any gap between two readings longer than a
threshold is time the process did not run. ``scripts/bench_realtime.py`` runs it beside its episodes, so its page
says what the machine's scheduler did during the run.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable


@dataclasses.dataclass(frozen=True)
class StallReport:
    """The gaps of one probe.

    Attributes:
        duration: How long the probe read the clock [s].
        threshold: The shortest gap counted as a stall [s].
        stalls: The gaps longer than ``threshold`` [s], longest first.
    """

    duration: float
    threshold: float
    stalls: tuple[float, ...]

    @property
    def count(self) -> int:
        """How many stalls the probe saw."""
        return len(self.stalls)

    @property
    def longest(self) -> float:
        """The longest stall [s] (0 if none)."""
        return self.stalls[0] if self.stalls else 0.0

    def describe(self) -> str:
        """One line for a results page, e.g. ``4 stalls > 1 ms in 60 s (longest 4.04 ms)``."""
        longest = f" (longest {self.longest * 1e3:.2f} ms)" if self.stalls else ""
        return f"{self.count} stalls > {self.threshold * 1e3:g} ms in {self.duration:.3g} s{longest}"


def probe_stalls(
    seconds: float = 30.0, threshold: float = 1e-3, clock: Callable[[], float] = time.perf_counter
) -> StallReport:
    """Read ``clock`` in a tight loop for ``seconds`` and report every gap longer than ``threshold``.

    Args:
        seconds: How long to probe [s], in ``(0, inf)``.
        threshold: The shortest gap that counts as a stall [s], in ``(0, seconds]``; the loop itself reads the
            clock every few hundred nanoseconds.
        clock: A monotonic clock in seconds (the default is the one the expert times its steps with).

    Returns:
        The stalls seen.

    Raises:
        ValueError: ``seconds`` or ``threshold`` is outside its range.
    """
    if not (isinstance(seconds, float | int) and 0 < seconds < math.inf):
        raise ValueError(f"seconds must be in (0, inf), got {seconds!r}")
    if not (isinstance(threshold, float | int) and 0 < threshold <= seconds):
        raise ValueError(f"threshold must be in (0, {seconds}] seconds, got {threshold!r}")
    stalls: list[float] = []
    start = last = clock()
    while last - start < seconds:
        now = clock()
        if now - last > threshold:
            stalls.append(now - last)
        last = now
    return StallReport(duration=last - start, threshold=float(threshold), stalls=tuple(sorted(stalls, reverse=True)))
