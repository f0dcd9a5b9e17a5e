"""Process scheduling of the graph's nodes: SCHED_FIFO priorities, as real-time control stacks use.

On this class of machine (2 cores, shared) a 1 kHz loop split over several processes loses most
of its deadlines to plain time-sharing: whenever both cores are busy (the recorder, a test, the
VM's own work) the controller waits for a time slice after its sample arrived. ros2_control runs
its loop thread under SCHED_FIFO for the same reason. Here each node process can put all its
threads (the Python main thread that runs callbacks and publishes, and the middleware's threads)
under SCHED_FIFO at a configured priority (rps3/config/graph.yaml): the critical chain (plant ->
controller) preempts everything else, the recorder preempts ordinary processes, and the kernel's
real-time throttling (sched_rt_runtime_us) still keeps 5 % of the CPU for the rest.

No ROS here; the nodes call :func:`apply_priority` once their middleware threads exist.
"""
from __future__ import annotations

import os

PRIORITY_MAX = 98          # 99 is left to the kernel's own watchdog threads


def _threads() -> list[int]:
    try:
        return sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError:                 # no procfs: the calling thread only
        return [0]


def apply_priority(priority: int) -> str:
    """Put every thread of this process under SCHED_FIFO at ``priority`` (1-98; 0 = leave the
    default time-sharing scheduler). Threads created later inherit it from their creator.

    Returns what was done, for logs and /diagnostics; a refusal by the OS (no CAP_SYS_NICE, or a
    platform without SCHED_FIFO) is reported in the text, not raised: the node still runs, at the
    default priority. An out-of-range priority is a ValueError naming the field and the limit.
    """
    if isinstance(priority, bool) or not isinstance(priority, int) or not 0 <= priority <= PRIORITY_MAX:
        raise ValueError(f"realtime_priority = {priority!r}: must be an integer in 0-{PRIORITY_MAX}")
    if priority == 0:
        return "SCHED_OTHER (default time-sharing)"
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_OTHER (this platform has no SCHED_FIFO)"
    threads = _threads()
    try:
        for tid in threads:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            except ProcessLookupError:       # a thread that ended meanwhile
                pass
    except PermissionError as exc:
        return f"SCHED_OTHER (SCHED_FIFO {priority} refused: {exc.strerror}; needs CAP_SYS_NICE)"
    return f"SCHED_FIFO {priority} ({len(threads)} threads)"


def current_policy() -> str:
    """The calling thread's policy and priority, e.g. ``SCHED_FIFO 80``."""
    if not hasattr(os, "sched_getscheduler"):
        return "unknown"
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    policy = os.sched_getscheduler(0)
    return f"{names.get(policy, policy)} {os.sched_getparam(0).sched_priority}"
