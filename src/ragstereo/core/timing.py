"""Wall time, this process's CPU time and the host's steal share over a stretch of work.

On a shared virtual machine the hypervisor may run other guests on our cores (Linux counts it as
"steal" in /proc/stat): wall time then grows while the work does not, so runs measured at different
times compare fairly by CPU time, and the steal share says how much the wall time was inflated.
CPU time is this process's, all its threads (DataLoader worker processes are not counted).
"""

from __future__ import annotations

import time


def _cpu_jiffies() -> tuple[int, int] | None:
    """(steal, total) jiffies of all CPUs since boot; None where /proc/stat is missing (not Linux)."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu" or len(fields) < 9:
        return None
    values = [int(v) for v in fields[1:9]]  # user nice system idle iowait irq softirq steal
    return values[7], sum(values)


class Clock:
    """Started on creation; :meth:`read` gives the seconds and the steal share since then."""

    def __init__(self):
        self._wall, self._cpu, self._jiffies = time.perf_counter(), time.process_time(), _cpu_jiffies()

    def read(self) -> dict:
        wall, cpu = time.perf_counter() - self._wall, time.process_time() - self._cpu
        now, steal = _cpu_jiffies(), None
        if now is not None and self._jiffies is not None:  # no tick elapsed: nothing was stolen
            steal = (now[0] - self._jiffies[0]) / max(now[1] - self._jiffies[1], 1)
        return {"wall": round(wall, 2), "cpu": round(cpu, 2), "steal": None if steal is None else round(steal, 4)}


def run_totals(seconds: dict) -> dict:
    """Total wall and CPU seconds and the wall-weighted steal share (None where a scene lacks them:
    a run resumed from a checkpoint written before they were recorded, or no /proc/stat)."""
    walls = [a + b for a, b in zip(seconds["learn"], seconds["evaluate"])]
    cpu, steal = seconds.get("cpu", []), seconds.get("steal", [])
    complete = lambda v: len(v) == len(walls) and None not in v
    return {"total": round(sum(walls), 2), "cpu_total": round(sum(cpu), 2) if complete(cpu) else None,
            "steal_share": round(sum(w * s for w, s in zip(walls, steal)) / max(sum(walls), 1e-9), 4)
            if complete(steal) else None}
