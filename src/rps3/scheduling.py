"""Process priorities of the graph's nodes: time-sharing weights (nice values) by role.

On this class of machine (2 cores, shared) a 1 kHz loop split over several processes loses
deadlines to plain time-sharing: whenever both cores are busy (the recorder, a test, the VM's own
work) the controller waits for a time slice after its sample arrived. Each node process therefore
runs all its threads (the Python main thread that runs callbacks and publishes, and the
middleware's threads) at a configured nice value (rps3/config/graph.yaml): the scheduler's weight
of a nice -10 thread is about 10x that of a nice 0 one, so the critical chain (plant ->
controller) gets the CPU first when it wakes, while nothing can starve.

SCHED_FIFO, what ros2_control uses for its control thread, is not for whole processes: under FIFO
two nodes of this graph (controller, estimator) spun at full CPU in the middleware's waits (their
time-shared helper threads never ran), which starves a 2-core machine. Nice values keep the
ordering without that failure mode; :func:`real_time_thread` puts single threads that sleep every
period (the plant's loop, the controller's callbacks) under FIFO, and
:func:`real_time_receive_threads` the middleware threads that hand those threads their messages.

No ROS here; the nodes call :func:`apply_niceness` once their middleware threads exist.
"""
from __future__ import annotations

import os
import re

NICE_MIN, NICE_MAX = -20, 19


def _threads() -> list[int]:
    try:
        return sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError:                 # no procfs: the calling thread only
        return [0]


def _check(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not NICE_MIN <= value <= NICE_MAX:
        raise ValueError(f"{name} = {value!r}: must be an integer in {NICE_MIN}..{NICE_MAX}")


def apply_niceness(niceness: int, middleware: int | None = None) -> str:
    """Give every thread of this process the nice value ``niceness`` (-20 .. 19; 0 = the default),
    or, with ``middleware``, the calling (main) thread ``niceness`` and every other thread (the
    middleware's, which exist once the node does) ``middleware``. Threads created later inherit
    the value of the thread that creates them.

    Returns what was done, for logs and /diagnostics. A refusal by the OS (a negative value needs
    CAP_SYS_NICE) is reported in the text, not raised: the node still runs, at the default
    priority. An out-of-range value is a ValueError naming the field and the limit.
    """
    _check("niceness", niceness)
    if middleware is None:
        middleware = niceness
    _check("middleware_niceness", middleware)
    if niceness == middleware == 0:
        return "nice 0 (default)"
    import threading
    main = threading.get_native_id()
    threads = _threads()
    try:
        for tid in threads:
            try:                             # Linux: per thread (tid 0: the calling thread)
                os.setpriority(os.PRIO_PROCESS, tid, niceness if tid in (0, main) else middleware)
            except ProcessLookupError:       # a thread that ended meanwhile
                pass
    except PermissionError as exc:
        return (f"nice 0 (nice {min(niceness, middleware)} refused: {exc.strerror}; a negative value "
                f"needs CAP_SYS_NICE)")
    if middleware == niceness:
        return f"nice {niceness} ({len(threads)} threads)"
    return f"nice {niceness} (main thread), {middleware} (its {len(threads) - 1} other threads)"


# s: how long a thread that wants the GIL waits before the holder is asked to drop it (Python's
# default: 5 ms, five periods).
GIL_SWITCH_INTERVAL = 1e-4


def real_time_thread(priority: int) -> str:
    """Put the calling thread under SCHED_FIFO at ``priority`` (1-99), as ros2_control runs its
    control loop: it then runs whenever it is ready, ahead of every time-shared thread. Only for a
    thread that sleeps every period (the plant's or a driver's 1 kHz loop): the rejected case above
    was whole processes whose middleware waits spin. Returns '' or why the OS refused.

    The process's switch interval drops to GIL_SWITCH_INTERVAL: the CPU is not all a Python
    thread needs, and a FIFO thread that wakes while another thread of its process holds the GIL
    (the plant's executor, serving a timer) would otherwise wait up to 5 ms for it."""
    if isinstance(priority, bool) or not isinstance(priority, int) or not 1 <= priority <= 99:
        raise ValueError(f"priority = {priority!r}: must be an integer in 1..99")
    import sys
    import threading
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    try:
        os.sched_setscheduler(threading.get_native_id(), os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return f"refused by the OS ({getattr(exc, 'strerror', None) or exc})"
    return ""



# Fast DDS's receive threads, one per transport port: each moves an arriving message from the port
# (shared memory, or UDP on loopback) into its reader's history, then sleeps on the port again.
RECEIVE_THREAD = re.compile(r"dds\.(shm|udp)\.\d+")


def real_time_receive_threads(priority: int) -> str:
    """Put this process's middleware receive threads (:data:`RECEIVE_THREAD`, which exist once the
    node does) under SCHED_FIFO at ``priority`` (1-99). A FIFO callback thread is only as prompt as
    the time-shared thread that delivers its message: at nice -10 on two busy cores the controller's
    shared-memory receive thread went without the CPU for 20-100 ms at a time, and its samples
    reached the controller that late, in order (docs/real-time.md, "Priorities"). The receive
    threads block on their port between messages, so they cannot starve a core. Returns '' or why
    the OS refused."""
    if isinstance(priority, bool) or not isinstance(priority, int) or not 1 <= priority <= 99:
        raise ValueError(f"priority = {priority!r}: must be an integer in 1..99")
    found = 0
    for tid in _threads():
        try:
            with open(f"/proc/self/task/{tid}/comm") as f:
                if not RECEIVE_THREAD.fullmatch(f.read().strip()):
                    continue
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            found += 1
        except (ProcessLookupError, FileNotFoundError):      # a thread that ended meanwhile
            pass
        except (OSError, AttributeError) as exc:
            return f"refused by the OS ({getattr(exc, 'strerror', None) or exc})"
    return "" if found else "no middleware receive thread found (not Fast DDS?)"
