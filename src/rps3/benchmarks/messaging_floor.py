"""The lockstep graph's messaging floor: the contract's critical round trip with no computation.

A lockstep step is a round trip between processes: the plant publishes joint_states(k) and
pressures(k), the controller answers valve_voltages(k), and only then can the plant step. This
measures how many such round trips per second this machine's middleware allows when nothing is
computed: a "plant" and a "controller" process exchange the contract's messages (same types,
payload sizes and lockstep QoS), while passive processes read the same three streams as the
estimator, the identification node and the recorder do. No real-time factor of the lockstep
graph can exceed round trips per second / 1000; the graph's own figure is compared with it in the
same run (``rps3 bench graph``).
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

WARMUP = 200

ROLE = r"""
import json, sys, time
import numpy as np
import rclpy, rclpy.task
from rclpy.experimental import EventsExecutor
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from rps3_msgs_py import contract as c, ros

role, cycles, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
from rps3.scheduling import apply_niceness
apply_niceness(int(sys.argv[4]))
rclpy.init()
node = rclpy.create_node(f"floor_{role}")
qos = ros.topic_qos(c.JOINT_STATES, "lockstep")
topics = {t.name: t for t in (c.JOINT_STATES, c.PRESSURES, c.VALVE_VOLTAGES)}
def payload(names, field, values):
    msg = ros.named_state(names)
    setattr(msg, field, ros.doubles(values))
    return msg
rods = payload(c.ROD_NAMES, "position", np.zeros(3))
pressures = payload(c.PRESSURE_NAMES, "effort", np.full(7, 5e5))
command = payload(c.VALVE_NAMES, "effort", np.full(3, 5.0))
def stamped(msg, k):
    ros.set_stamp(msg.header, k * c.CONTROL_PERIOD_NS)
    return serialize_message(msg)
done = rclpy.task.Future()
state = {"k": 0, "got": 0, "t0": None}
if role == "plant":
    pub_rods = node.create_publisher(JointState, c.JOINT_STATES.name, qos)
    pub_p = node.create_publisher(JointState, c.PRESSURES.name, qos)
    def on_command(raw):
        state["k"] += 1
        if state["k"] == WARMUP:
            state["t0"] = time.perf_counter()
        if state["k"] >= cycles:
            done.set_result(True)
            return
        pub_rods.publish(stamped(rods, state["k"]))
        pub_p.publish(stamped(pressures, state["k"]))
    node.create_subscription(JointState, c.VALVE_VOLTAGES.name, on_command, qos, raw=True)
elif role == "controller":
    pub_u = node.create_publisher(JointState, c.VALVE_VOLTAGES.name, qos)
    def on_sample(raw):
        state["got"] += 1
        if state["got"] % 2 == 0:          # both halves of measurement(k) arrived
            pub_u.publish(stamped(command, state["got"] // 2))
    for name in (c.JOINT_STATES.name, c.PRESSURES.name):
        node.create_subscription(JointState, name, on_sample, qos, raw=True)
elif role == "publisher":                   # publish() cost, back to back and paced at 1 kHz
    pub_rods = node.create_publisher(JointState, c.JOINT_STATES.name, qos)
else:                                       # a passive reader of all three streams
    for name in topics:
        node.create_subscription(JointState, name, lambda raw: None, qos, raw=True)
executor = EventsExecutor()
executor.add_node(node)
deadline = time.monotonic() + seconds
if role == "publisher":
    while pub_rods.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)                          # the reader's side of the match settles
    def cost_us(pause):
        spent = 0.0
        for k in range(cycles):
            if pause:
                time.sleep(pause)
            data = stamped(rods, k)
            started = time.thread_time()
            pub_rods.publish(data)
            spent += time.thread_time() - started
        return 1e6 * spent / cycles
    print(json.dumps({"back_to_back_us": cost_us(0.0), "paced_us": cost_us(1e-3)}))
    done.set_result(True)
if role == "plant":
    time.sleep(2.0)                          # discovery
    executor.spin_until_future_complete(done, timeout_sec=0.5)
    pub_rods.publish(stamped(rods, 0))
    pub_p.publish(stamped(pressures, 0))
while not done.done() and time.monotonic() < deadline:
    executor.spin_until_future_complete(done, timeout_sec=0.1)
if role == "plant":
    wall = time.perf_counter() - state["t0"] if state["t0"] else float("nan")
    print(json.dumps({"cycles": state["k"] - WARMUP, "wall": wall}))
""".replace("WARMUP", str(WARMUP))


def _role_result(main: list[str], beside: list[list[str]], environment: dict, timeout: float) -> dict:
    """Run the role command ``main`` while the roles ``beside`` run in processes of their own;
    return the JSON result ``main`` printed last."""
    others = [subprocess.Popen(command, env=environment, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
              for command in beside]
    try:
        out = subprocess.run(main, env=environment, capture_output=True, text=True, timeout=timeout + 30)
    finally:
        for proc in others:
            proc.terminate()
        for proc in others:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
    lines = [line for line in out.stdout.splitlines() if line.startswith("{")]
    if not lines:
        raise RuntimeError(f"messaging floor: the {main[3]} process printed no result ({out.stderr[-500:]})")
    return json.loads(lines[-1])


def measure(cycles: int = 5000, passive_readers: int = 3, timeout: float = 120.0) -> dict:
    """Round trips per second of the contract's critical path with ``passive_readers`` extra
    readers of every stream (the estimator, identification and recorder of the graph)."""
    from ..config.graph import load_graph_config
    from ..launcher import node_environment          # the environment the graph's nodes get
    environment = node_environment(Path(tempfile.mkdtemp(prefix="rps3-floor-")))
    nice = load_graph_config().niceness              # and the nice values of the roles they stand for
    niceness = {"plant": nice.plant, "controller": nice.controller, "passive": nice.recorder}

    def command(role):
        return [sys.executable, "-c", ROLE, role, str(cycles), str(timeout), str(niceness[role])]
    result = _role_result(command("plant"), [command(r) for r in ["controller"] + ["passive"] * passive_readers],
                          environment, timeout)
    rate = result["cycles"] / result["wall"] if result["wall"] > 0 else float("nan")
    return {"round_trips_per_s": rate, "passive_readers": passive_readers, "cycles": result["cycles"]}


def publish_cost(cycles: int = 2000, timeout: float = 120.0) -> dict:
    """CPU (us, the publishing thread's) of one publish() of joint_states to one reader process,
    back to back and with a 1 ms sleep before each, as a 1 kHz node publishes: on a virtual
    machine a thread that slept comes back cold, and the same call costs several times more."""
    from ..launcher import node_environment
    environment = node_environment(Path(tempfile.mkdtemp(prefix="rps3-publish-")))

    def command(role):
        return [sys.executable, "-c", ROLE, role, str(cycles), str(timeout), "0"]
    return _role_result(command("publisher"), [command("passive")], environment, timeout)


if __name__ == "__main__":      # python -m rps3.benchmarks.messaging_floor
    for readers in (0, 3):
        r = measure(passive_readers=readers)
        print(f"{readers} passive readers: {r['round_trips_per_s']:.0f} round trips/s")


def wake_cost_us(sleeps: int = 2000, period: float = 1e-3) -> float:
    """CPU (us) one thread spends per sleep and wake-up at 1 kHz, on its own account: what an
    idle process pays, before any work, for each message that wakes it (on a virtual machine the
    timer and the wake-up are trapped and costly: measured here 45-125 us, against ~15 us for a
    whole publish to four readers that are already awake)."""
    started = time.thread_time()
    for _ in range(sleeps):
        time.sleep(period)
    return 1e6 * (time.thread_time() - started) / sleeps
