"""The Ray backend's cluster: an existing one at an address, or a local one that dies with its driver.

:func:`connect` reuses a Ray the process has already initialised, joins the cluster at ``address`` (or at
``$RAY_ADDRESS``), or else starts a new local Ray on this machine: ``num_cpus`` CPUs, bound to the loopback
address, without the dashboard's web UI.

A local Ray started by ``ray.init()`` ties its head processes (GCS server, raylet) to the driver with the
kernel's parent-death signal, so they die with a killed driver, and its workers exit when their raylet is gone.
The raylet's agents (``ray::DashboardAgent``, ``ray::RuntimeEnvAgent``) do not: on a SIGKILLed driver they
notice their raylet is gone, then wait about two minutes trying to report it to the dead GCS. So a local
cluster started here comes with a *reaper*: a small process detached from the driver's terminal (untouched by
Ctrl-C or a signal to the driver's process group) that reads a pipe from the driver and keeps a record of the
cluster's processes (what ``ray.init`` started, and their descendants, with their start times, so a reused pid
is never mistaken for one). When the pipe closes (the driver exited or was killed) it terminates the recorded
processes still running (SIGTERM, then SIGKILL after :data:`GRACE` s), and it exits by itself once they are all
gone (after ``ray.shutdown()``). It reads ``/proc``, so it runs on Linux only; elsewhere Ray's own cleanup
applies. An existing cluster (``address``) is never touched.

The module runs as the reaper's script (``python cluster.py PID:START ...``) and so imports only the standard library
at module level.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import Any

INTERVAL = 0.5
"""Seconds between the reaper's scans of the process table."""
GRACE = 1.0
"""Seconds the reaper waits after SIGTERM before SIGKILL."""

_REAPER: dict[str, Any] = {}
"""The current local cluster's reaper (``process``) and the write end of its pipe (``pipe``)."""


def process_table() -> dict[int, tuple[int, int, str]]:
    """Every running process of this machine as ``pid → (parent pid, start time in clock ticks, command name)``.

    Zombies (exited, not yet waited for) are left out. Empty where there is no ``/proc``.
    """
    table = {}
    try:
        entries = os.listdir("/proc")
    except OSError:
        return {}
    for entry in entries:
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:  # exited meanwhile
            continue
        name, fields = stat[stat.index("(") + 1 : stat.rindex(")")], stat[stat.rindex(")") + 2 :].split()
        if fields[0] not in ("Z", "X"):  # a zombie has exited; only its parent's wait is missing
            table[int(entry)] = (int(fields[1]), int(fields[19]), name)
    return table


def descendants(roots: dict[int, int], table: dict[int, tuple[int, int, str]]) -> dict[int, int]:
    """``roots`` (``pid → start time``) still running, and all their running descendants, by pid → start time."""
    alive = {pid: start for pid, start in roots.items() if pid in table and table[pid][1] == start}
    children: dict[int, list[int]] = {}
    for pid, (parent, _, _) in table.items():
        children.setdefault(parent, []).append(pid)
    todo = list(alive)
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in alive:
                alive[child] = table[child][1]
                todo.append(child)
    return alive


def _signal(processes: dict[int, int], sig: signal.Signals) -> dict[int, int]:
    """Send ``sig`` to the processes (pid → start time) still running and their descendants; return those."""
    running = descendants(processes, process_table())
    for pid in running:
        with contextlib.suppress(OSError):  # exited meanwhile
            os.kill(pid, sig)
    return running


def terminate(processes: dict[int, int]) -> None:
    """SIGTERM the processes (pid → start time) still running, then SIGKILL those left after :data:`GRACE` s."""
    running = _signal(processes, signal.SIGTERM)
    deadline = time.monotonic() + GRACE
    while running and time.monotonic() < deadline:
        time.sleep(0.05)
        running = descendants(running, process_table())
    _signal(running, signal.SIGKILL)


def reap(processes: dict[int, int]) -> None:
    """The reaper's loop: record the cluster's processes until standard input closes, then terminate them.

    Args:
        processes: The cluster's processes when it started (pid → start time); their descendants join as they
            appear. ``ready`` on standard output tells the driver that they are on record.
    """
    import select

    tracked = descendants(processes, process_table())
    os.write(sys.stdout.fileno(), b"ready\n")
    while tracked:
        ready, _, _ = select.select([sys.stdin.fileno()], [], [], INTERVAL)
        if ready and not os.read(sys.stdin.fileno(), 4096):
            terminate(tracked)  # the driver is gone
            return
        # Keep the dead out (their pids may be reused) and add the new (workers start on demand).
        tracked = descendants(tracked, process_table())


def _children(pid: int) -> dict[int, int]:
    return {child: start for child, (parent, start, _) in process_table().items() if parent == pid}


def start_local(num_cpus: int) -> None:
    """``ray.init`` a local cluster of ``num_cpus`` CPUs on the loopback address, with a reaper on Linux.

    Returns once the reaper has the cluster's processes on record, so a driver killed at any later moment takes
    them along.
    """
    import ray

    before = _children(os.getpid())
    # "local": a new cluster, even if `ray start` left one on this machine (which ray.init() would join).
    ray.init("local", num_cpus=num_cpus, include_dashboard=False, log_to_driver=False, _node_ip_address="127.0.0.1")
    started = descendants({pid: t for pid, t in _children(os.getpid()).items() if pid not in before}, process_table())
    if not started:  # no /proc: nothing to record
        return
    if "pipe" in _REAPER:  # the previous local cluster's reaper: it exits once that cluster's processes are gone
        os.close(_REAPER.pop("pipe"))
        _REAPER.pop("process").poll()
    read_end, write_end = os.pipe()  # not inherited by anything the driver starts later
    reaper = subprocess.Popen(
        [sys.executable, "-I", str(Path(__file__).resolve()), *(f"{pid}:{t}" for pid, t in sorted(started.items()))],
        stdin=read_end,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    os.close(read_end)
    _REAPER.update(process=reaper, pipe=write_end)
    assert reaper.stdout is not None
    with reaper.stdout:
        if reaper.stdout.readline() != b"ready\n":  # it died before recording: the cluster runs without one
            warnings.warn("the local Ray's reaper did not start; a killed driver may leave Ray processes", stacklevel=2)


def connect(address: str | None, num_cpus: int) -> Any:
    """The ``ray`` module, initialised (see the module): as it is, at ``address``, or as a new local cluster.

    Args:
        address: A cluster's address; ``None`` is ``$RAY_ADDRESS`` if set, else a new local cluster.
        num_cpus: CPUs of a new local cluster.

    Raises:
        RuntimeError: Ray is not installed.
    """
    try:
        import ray
    except ImportError as error:  # pragma: no cover - ray is a dependency of the test extra
        raise RuntimeError("backend='ray' needs Ray: pip install -c constraints.txt '.[ray]'") from error
    address = address or os.environ.get("RAY_ADDRESS") or None
    if not ray.is_initialized():
        if address is None:
            start_local(num_cpus)
        else:
            ray.init(address=address, log_to_driver=False)
    return ray


if __name__ == "__main__":
    reap({int(pid): int(start) for pid, start in (arg.split(":") for arg in sys.argv[1:])})
