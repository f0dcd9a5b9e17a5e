"""One node process: rclpy.init, the nodes on one EventsExecutor, a clean stop on SIGINT and
SIGTERM or when the launcher is gone, and the exit code the launcher supervises."""
from __future__ import annotations

import faulthandler
import os
import sys
import time
from typing import Callable, NoReturn

import rclpy
import rclpy.node
import rclpy.task

from rps3_msgs_py import contract as c

from .node import steady_clock


class StopRequest:
    """SIGINT/SIGTERM end the node between two callbacks, never inside one.

    rclpy's own handlers let Python raise KeyboardInterrupt wherever the main thread stands: in
    the recorder that was once the middle of ``BagWriter.write``, and close() then wrote the half
    message record into the bag (seen in CI: a segment rosbags could not read). Here the first
    signal only sets :attr:`requested`; a steady timer of the node's (:meth:`watch`) sees it
    between two callbacks and completes the node's ``done`` future, which ends the spin. (A flag
    checked between spin slices would not do: the EventsExecutor honours a spin timeout only
    when its queue runs empty, which a loaded 1 kHz node's never does.) A second signal raises
    KeyboardInterrupt as usual, for a user whose node hangs in a callback.

    A process started by a supervisor (``contract.SUPERVISOR_PID_ENV``, set by rps3.launcher) is
    asked to stop the same way once its parent is no longer that supervisor: a launcher killed
    with SIGKILL cannot stop its nodes, and they would otherwise run on as orphans.
    """

    SIGNALS = ("SIGINT", "SIGTERM")
    POLL_PERIOD = 0.1           # s: how soon a stop request is seen

    def __init__(self):
        import signal
        self.requested = False
        supervisor = os.environ.get(c.SUPERVISOR_PID_ENV, "")
        self.supervisor_pid = int(supervisor) if supervisor.isdigit() else None
        for name in self.SIGNALS:
            signal.signal(getattr(signal, name), self._handle)

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def supervisor_gone(self) -> bool:
        return self.supervisor_pid is not None and os.getppid() != self.supervisor_pid

    def watch(self, node) -> None:
        """A steady timer of the node's completes its done future (code 0) once a stop is asked
        and the node is ready to stop (``ready_to_stop()``, if it has one: the recorder drains)."""
        ready = getattr(node, "ready_to_stop", lambda: True)

        def check() -> None:
            if not self.requested and self.supervisor_gone():
                self.requested = True
                node.get_logger().warning(f"supervisor (pid {self.supervisor_pid}) is gone: stopping")
            if self.requested and not node.done.done() and ready():
                node.done.set_result(0)
        node.create_timer(self.POLL_PERIOD, check, clock=steady_clock())


def freeze_objects() -> None:
    """Move every object that exists now out of the cyclic collector's reach: once the nodes are
    built, and in real time once an episode is set up (its plan, model tables, warmed kernels).

    Left alone, Python runs full collections over everything the imports made (100-160 thousand
    objects per node process here, 60-330 ms per collection on this VM) in the first seconds of a
    run: on the real-time graph a controller stalled 166 ms by one tripped the plant's 20 ms
    command watchdog, and one over an episode's set-up held it ~55 ms at the episode's start.
    Frozen, they are never traversed again, and later collections see only the objects made since
    (``gc.freeze``; the objects themselves live on as usual).
    """
    import gc
    gc.collect()
    gc.freeze()


def run_node(factory: Callable, args=None) -> NoReturn:
    """One node, one process: :func:`run_nodes` with a single factory."""
    run_nodes([factory], args)


def run_nodes(factories: list[Callable], args=None) -> NoReturn:
    """rclpy.init, build the nodes, spin them on one EventsExecutor until they are done or the
    process is asked to stop (SIGINT/SIGTERM: :class:`StopRequest`), then close, destroy and shut
    down, and end the process with its exit code. What would be left after that is the
    interpreter's own teardown, in which rclpy's event handlers can hang for good (seen: a plant
    that outlived SIGINT and SIGTERM in rclpy.event_handler's __exit__, faulthandler's stacks in
    its log); nothing of the nodes' remains to finalise by then, so the process leaves at once.

    A node that finishes with code 0 while others still run (the sequencer at the end of a run) is
    closed and removed on its own; a node that finishes with another code, or an exception out of
    any callback, ends the process with that code (1 for an exception), every node closed: as a
    node of its own process would have exited, which is what the launcher supervises.

    EventsExecutor.spin() of this rclpy build stops dispatching after the first timer event, and
    spin_until_future_complete() without a timeout busy-loops and never lets Python see a signal;
    so the loop spins on a future any node's completion completes, in 0.1 s slices.
    """
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    stop = StopRequest()
    faulthandler.enable()       # SIGABRT (rps3.launcher's last word to a hung node): every stack
    c.use_graph_transport()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    nodes: list = []
    code = 0
    profiler = None
    executor = None
    try:
        executor = EventsExecutor()
        for factory in factories:
            node = factory()
            nodes.append(node)
            executor.add_node(node)
            node.on_executor(executor) if hasattr(node, "on_executor") else None
            stop.watch(node)
        changed = [rclpy.task.Future()]

        def on_done(_future) -> None:
            if not changed[0].done():
                changed[0].set_result(None)
        for node in nodes:
            node.done.add_done_callback(on_done)
        names = ",".join(node.get_name() for node in nodes)
        # a node that is not a GraphNode waits for nothing (GraphNode.check_connected)
        waiting = [n.connected for n in nodes if hasattr(n, "connected")]

        def on_connected(_future=None) -> None:
            waiting[:] = [f for f in waiting if not f.done()]
            if not waiting:
                print(f"{c.Status.CONNECTED} {names}", flush=True)
        freeze_objects()
        print(f"{c.Status.UP} {names}", flush=True)
        for future in list(waiting):
            future.add_done_callback(on_connected)
        if not waiting:
            on_connected()
        profile_dir = os.environ.get("RPS3_PROFILE_DIR")
        if profile_dir:           # developer aid: one cProfile dump per process (rps3 bench graph --profile)
            import cProfile
            profiler = cProfile.Profile()
            profiler.enable()
        running = list(nodes)
        while running:
            for node in [n for n in running if n.done.done()]:
                result = int(node.done.result() or 0)
                if result != 0:
                    code = result
                    running = []
                    break
                running.remove(node)
                if running:                 # the others go on without it (and its writers go now,
                    # so that a recorder beside it sees them gone). The EventsExecutor can still hold
                    # an event of its timers: GraphNode's callbacks do nothing once the node is done
                    # (seen: a destroyed sequencer's diagnostics raised InvalidHandle out of the spin).
                    for timer in node.timers:
                        timer.cancel()
                    executor.remove_node(node)
                    code = code or _close(node, time.monotonic() + ACK_WAIT)
                    nodes.remove(node)
            if running:
                if changed[0].done():
                    changed[0] = rclpy.task.Future()
                executor.spin_until_future_complete(changed[0], timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass                      # a second stop signal, or the context shut down: an ordinary end
    except Exception as exc:  # report, then exit non-zero so the launcher sees the crash
        names = ", ".join(n.get_name() for n in nodes) or "rps3 node"
        print(f"{names}: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        import traceback
        traceback.print_exc()
        code = 1
    finally:
        if profiler is not None:
            profiler.disable()
            label = "+".join(n.get_name() for n in nodes) or "process"
            profiler.dump_stats(os.path.join(os.environ["RPS3_PROFILE_DIR"], f"{label}-{os.getpid()}.prof"))
        acked_by = time.monotonic() + ACK_WAIT         # one budget for all the process's nodes
        for node in nodes:
            failed = _close(node, acked_by)
            code = code or failed
        if executor is not None:
            # an EventsExecutor that is not shut down keeps the context's participant alive past
            # rclpy's shutdown, and with it the Fast DDS shared-memory segment (0.5 MB of /dev/shm
            # per process and run: os._exit below runs no destructor)
            executor.shutdown()
        try:
            rclpy.try_shutdown()
        except RuntimeError as exc:     # the context was shut down meanwhile (a race in rclpy)
            if "already called" not in str(exc):
                raise
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


# s at shutdown, per process (a container's nodes share it): for the readers to acknowledge what
# its writers published. Per node, a container's 7 nodes could take 7 s, beyond the launcher's
# SIGINT grace (rps3.launcher.GRACE_SIGINT, 5 s).
ACK_WAIT = 1.0


def _close(node, acked_by: float) -> int:
    """The node's close() (files, bags), then destroy_node; 1 when close() failed, else 0.

    Before its writers go away, each reliable one waits (until ``acked_by``, steady s) until every reader still
    matched has acknowledged every sample: a sample the recorder has not yet received could no
    longer be repaired once its writer is gone (seen under load: the last 2 rod samples of an
    interrupted run missing from the bag). Best-effort writers return at once."""
    failed = 0
    try:
        node.close()
    except Exception as exc:
        print(f"{node.get_name()} close: {exc}", file=sys.stderr)
        failed = 1
    from rclpy.duration import Duration
    for publisher in list(node.publishers):
        left = acked_by - time.monotonic()
        if left <= 0.0:
            break
        publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
    node.destroy_node()
    return failed


