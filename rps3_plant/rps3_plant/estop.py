"""The operator's e-stop: latch it (anyone may) or reset it (only a holder of the run's key).

``./rps3 estop engage|reset`` and ``ros2 run rps3_plant estop engage|reset`` run :func:`main`.
Engage calls the plant's ``estop`` service (std_srvs/SetBool, True); ``ros2 topic pub --once
/estop std_msgs/msg/Bool "{data: true}"`` does the same with any QoS. Reset publishes a reset
sealed with the run's key (rps3.authentication.seal_reset) on ``estop_reset`` and waits until the
plant's sealed ``valve_gate`` report no longer says ``estop``: the valves then stay at null until
the controller starts a new initialisation epoch, which it does by itself.
"""
from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path

from rps3_msgs_py import contract as c


QUIET = 0.3        # s without a new valve_gate report: the latched history has all come in


class EstopError(RuntimeError):
    """The e-stop request did not take effect; the message says what is missing."""


def engage(namespace: str = "", timeout: float = 10.0) -> str:
    """Latch the e-stop of the plant under ``namespace``; the plant's reply."""
    from std_srvs.srv import SetBool
    with Client(namespace) as client:
        service = client.node.create_client(SetBool, c.ESTOP_SERVICE)
        if not service.wait_for_service(timeout_sec=timeout):
            raise EstopError(f"no plant serves {client.name(c.ESTOP_SERVICE)} within {timeout:g} s")
        reply = client.call(service, SetBool.Request(data=True), timeout)
        if not reply.success:
            raise EstopError(f"refused: {reply.message}")
        return reply.message


def reset(key_file: Path, namespace: str = "", timeout: float = 10.0):
    """Reset the e-stop of the plant under ``namespace`` with the key in ``key_file``; the plant's
    gate report after it (rps3.supervisor.GateStatus; the one before when the e-stop was not
    latched). EstopError when no plant listens or the plant did not take it."""
    from std_msgs.msg import String
    from rps3.authentication import CommandKey, seal_reset
    from rps3.safety import InputRejected
    from rps3.supervisor import GATE_ESTOP, GateStatus
    from rps3_msgs_py import ros
    key = CommandKey.load(key_file)
    with Client(namespace) as client:
        reports = []
        lock = threading.Lock()

        def on_gate(msg):
            try:
                status = GateStatus.from_json(msg.data, key)
            except InputRejected:
                return                          # not the plant of this key: not its word
            with lock:
                reports.append(status)
        client.node.create_subscription(String, c.VALVE_GATE.name, on_gate, ros.topic_qos(c.VALVE_GATE, "real_time"))
        writer = client.node.create_publisher(String, c.ESTOP_RESET.name, ros.topic_qos(c.ESTOP_RESET, "real_time"))
        topic = client.name(c.ESTOP_RESET.name)
        client.wait(lambda: writer.get_subscription_count() > 0, timeout, f"no plant listens on {topic}")
        client.wait(lambda: bool(reports), timeout,
                    f"no valve_gate report sealed with {key_file} from the plant on {topic}: another run's key?")
        client.settle(lambda: len(reports), QUIET, timeout)      # the latched history, to its newest
        with lock:
            before = reports[-1]
        if before.reason != GATE_ESTOP:
            return before
        count = len(reports)
        writer.publish(String(data=seal_reset(key, namespace.strip("/"), time.time_ns())))
        client.wait(lambda: any(r.reason != GATE_ESTOP for r in reports[count:]), timeout,
                    f"the plant did not take the reset within {timeout:g} s (its log and /diagnostics "
                    f"name the refused field)")
        with lock:
            return next(r for r in reports[count:] if r.reason != GATE_ESTOP)


class Client:
    """A node of its own context, spun in a background thread: an operator's tool beside the
    graph (this module's requests, rps3_plant.attacks)."""

    def __init__(self, namespace: str, name: str = "rps3_estop"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, namespace="/" + namespace.strip("/"), context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.spinner = threading.Thread(target=self._spin, daemon=True)
        self.spinner.start()

    def _spin(self):
        from rclpy.executors import ExternalShutdownException
        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass

    def destroy_publisher(self, publisher, timeout: float = 5.0) -> None:
        """Destroy one of this node's publishers on the spinning thread. Destroyed from another
        thread while the executor builds its wait set, rclpy raises InvalidHandle there and the
        spin ends: the tool then hears nothing more."""
        done = threading.Event()

        def destroy():
            self.node.destroy_publisher(publisher)
            done.set()
        self.executor.create_task(destroy)
        if not done.wait(timeout):
            raise EstopError(f"a publisher of {self.node.get_name()} was not destroyed within {timeout:g} s")

    def name(self, relative: str) -> str:
        return self.node.resolve_topic_name(relative)

    def wait(self, condition, timeout: float, failure: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise EstopError(failure)
            time.sleep(0.02)

    def settle(self, count, quiet: float, timeout: float) -> None:
        """Wait until ``count()`` has not changed for ``quiet`` s (at most ``timeout`` s)."""
        deadline = time.monotonic() + timeout
        last, since = count(), time.monotonic()
        while time.monotonic() - since < quiet and time.monotonic() < deadline:
            time.sleep(0.02)
            if count() != last:
                last, since = count(), time.monotonic()

    def call(self, client, request, timeout: float):
        future = client.call_async(request)
        self.wait(future.done, timeout, f"no reply from {client.srv_name} within {timeout:g} s")
        return future.result()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.context.try_shutdown()
        self.spinner.join(timeout=2.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", choices=("engage", "reset"), help="latch the e-stop, or reset it")
    parser.add_argument("--namespace", default="", help="the platform's namespace ('' for none)")
    parser.add_argument("--key", type=Path, default=None,
                        help="reset: the run's command key (./rps3 launch: <run>/state/<namespace or root>/"
                             "command.key; default $ROS_HOME/rps3/command.key, the nodes' own default)")
    parser.add_argument("--timeout", type=float, default=10.0, help="s to wait for the plant")


def run(args) -> int:
    from rps3.authentication import CommandKeyError, default_key_path
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")     # as every rps3 process
    try:
        if args.action == "engage":
            print(engage(args.namespace, args.timeout))
        else:
            gate = reset(args.key or default_key_path(), args.namespace, args.timeout)
            print(f"the valve gate is {gate.state}{' (' + gate.reason + ')' if gate.reason else ''}: {gate.message}")
    except (EstopError, CommandKeyError) as exc:
        print(f"estop {args.action}: {exc}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    from rclpy.utilities import remove_ros_args
    parser = argparse.ArgumentParser(prog="ros2 run rps3_plant estop", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    return run(parser.parse_args(remove_ros_args(sys.argv if argv is None else argv)[1:]))


if __name__ == "__main__":
    sys.exit(main())
