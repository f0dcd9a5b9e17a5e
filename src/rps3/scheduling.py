"""Process priorities of the graph's nodes: time-sharing weights (nice values) by role.

On this class of machine (2 cores, shared) a 1 kHz loop split over several processes loses
deadlines to plain time-sharing: whenever both cores are busy (the recorder, a test, the VM's own
work) the controller waits for a time slice after its sample arrived. Each node process therefore
runs all its threads (the Python main thread that runs callbacks and publishes, and the
middleware's threads) at a configured nice value (rps3/config/graph.yaml): the scheduler's weight
of a nice -10 thread is about 10x that of a nice 0 one, so the critical chain (plant ->
controller) gets the CPU first when it wakes, while nothing can starve.

SCHED_FIFO, what ros2_control uses for its control thread, was measured and rejected here: under
FIFO two nodes of this graph (controller, estimator) spun at full CPU in the middleware's waits
(their time-shared helper threads never ran), which starves a 2-core machine. Nice values keep
the ordering without that failure mode.

No ROS here; the nodes call :func:`apply_niceness` once their middleware threads exist.
"""
from __future__ import annotations

import os

NICE_MIN, NICE_MAX = -20, 19


def _threads() -> list[int]:
    try:
        return sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError:                 # no procfs: the calling thread only
        return [0]


def apply_niceness(niceness: int) -> str:
    """Give every thread of this process the nice value ``niceness`` (-20 .. 19; 0 = the default).
    Threads created later inherit it from their creator.

    Returns what was done, for logs and /diagnostics. A refusal by the OS (a negative value needs
    CAP_SYS_NICE) is reported in the text, not raised: the node still runs, at the default
    priority. An out-of-range value is a ValueError naming the field and the limit.
    """
    if isinstance(niceness, bool) or not isinstance(niceness, int) or not NICE_MIN <= niceness <= NICE_MAX:
        raise ValueError(f"niceness = {niceness!r}: must be an integer in {NICE_MIN}..{NICE_MAX}")
    if niceness == 0:
        return "nice 0 (default)"
    threads = _threads()
    try:
        for tid in threads:
            try:
                os.setpriority(os.PRIO_PROCESS, tid, niceness)     # Linux: per thread
            except ProcessLookupError:       # a thread that ended meanwhile
                pass
    except PermissionError as exc:
        return f"nice 0 (nice {niceness} refused: {exc.strerror}; a negative value needs CAP_SYS_NICE)"
    return f"nice {niceness} ({len(threads)} threads)"
