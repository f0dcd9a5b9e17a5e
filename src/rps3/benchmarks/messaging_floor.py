"""The graph's messaging floors: the contract's critical round trip with no computation.

Lockstep: a step is a round trip between processes: the plant publishes joint_states(k) and
pressures(k), the controller answers valve_voltages(k), and only then can the plant step. This
measures how many such round trips per second this machine's middleware allows when nothing is
computed: a "plant" and a "controller" process exchange the contract's messages (same types,
payload sizes and lockstep QoS), while passive processes read the same three streams as the
estimator, the identification node and the recorder do. No real-time factor of the lockstep
graph can exceed round trips per second / 1000; the graph's own figure is compared with it in the
same run (``rps3 bench graph``).

Real time (:func:`real_time_floor`): the plant's 1 kHz wall-clock loop publishes the same
measurement with real-time QoS and a controller process answers each sample at once; the share of
cycles answered within 1 ms, against a bare 1 kHz loop (:data:`BARE_LOOP`, no ROS) run at the same
time, bounds what the real-time graph of separate processes can reach.
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

WARMUP = 200

BARE_LOOP = r"""
import sys, time, numpy as np
from rps3.scheduling import apply_niceness
seconds, out, niceness = float(sys.argv[1]), sys.argv[2], int(sys.argv[3])
print("rps3 bench graph: bare loop", apply_niceness(niceness), file=sys.stderr, flush=True)
period = 1_000_000
n = int(seconds * 1000)
wake = np.empty(n, dtype=np.int64)
deadline = time.monotonic_ns() + period
for i in range(n):
    now = time.monotonic_ns()
    if now < deadline:
        time.sleep((deadline - now) * 1e-9)
    wake[i] = time.monotonic_ns() - deadline      # lateness of this cycle
    deadline += period
np.save(out, wake)
"""

ROLE = r"""
import json, sys, time
import numpy as np
import rclpy, rclpy.task
from rclpy.experimental import EventsExecutor
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from rps3_msgs_py import cdr, contract as c, ros

role, cycles, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
from rps3.scheduling import apply_niceness
apply_niceness(int(sys.argv[4]))
clock_mode = sys.argv[5]
rclpy.init()
node = rclpy.create_node(f"floor_{role}")
qos = ros.topic_qos(c.JOINT_STATES, clock_mode)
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
if role == "plant" and clock_mode == "real_time":
    # the plant's real-time loop (absolute 1 ms deadlines on a thread of its own) with the
    # controller's answers taken by the executor: when did the command for sample k arrive?
    import threading
    pub_rods = node.create_publisher(JointState, c.JOINT_STATES.name, qos)
    pub_p = node.create_publisher(JointState, c.PRESSURES.name, qos)
    published = np.full(cycles, -1, dtype=np.int64)
    answered = np.full(cycles, -1, dtype=np.int64)
    def on_command(raw):
        k = cdr.stamp_ns(raw) // c.CONTROL_PERIOD_NS
        if 0 <= k < cycles and answered[k] < 0:
            answered[k] = time.monotonic_ns()
    node.create_subscription(JointState, c.VALVE_VOLTAGES.name, on_command, qos, raw=True)
    def loop():
        deadline = time.monotonic_ns() + c.CONTROL_PERIOD_NS
        for k in range(cycles):
            now = time.monotonic_ns()
            if now < deadline:
                time.sleep((deadline - now) * 1e-9)
            if time.monotonic_ns() - deadline < c.CONTROL_PERIOD_NS:   # else: a missed cycle
                published[k] = time.monotonic_ns()
                pub_rods.publish(stamped(rods, k))
                pub_p.publish(stamped(pressures, k))
            deadline += c.CONTROL_PERIOD_NS
        time.sleep(0.05)
        done.set_result(True)
elif role == "plant":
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
    halves = {}
    def on_sample(raw):
        stamp = cdr.stamp_ns(raw)
        if halves.pop(stamp, None) is None:    # the other half of measurement(k) is still to come
            halves[stamp] = True
            return
        ros.set_stamp(command.header, stamp)
        pub_u.publish(serialize_message(command))
        for old in [s for s in halves if s < stamp]:       # real time: a lost half never comes
            del halves[old]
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
    while pub_rods.get_subscription_count() < 1 and time.monotonic() < deadline:
        executor.spin_until_future_complete(done, timeout_sec=0.05)
    time.sleep(2.0)                          # the other readers' discovery
    executor.spin_until_future_complete(done, timeout_sec=0.5)
    if clock_mode == "real_time":
        print("STARTED", flush=True)
        threading.Thread(target=loop, daemon=True).start()
    else:
        pub_rods.publish(stamped(rods, 0))
        pub_p.publish(stamped(pressures, 0))
while not done.done() and time.monotonic() < deadline:
    executor.spin_until_future_complete(done, timeout_sec=0.1)
if role == "plant" and clock_mode == "real_time":
    print(json.dumps({"published": published.tolist(), "answered": answered.tolist()}))
elif role == "plant":
    wall = time.perf_counter() - state["t0"] if state["t0"] else float("nan")
    print(json.dumps({"cycles": state["k"] - WARMUP, "wall": wall}))
""".replace("WARMUP", str(WARMUP))


def _role_result(main: list[str], beside: list[list[str]], environment: dict, timeout: float,
                 alongside: list[str] | None = None) -> dict:
    """Run the role command ``main`` while the roles ``beside`` run in processes of their own;
    return the JSON result ``main`` printed last. ``alongside``: a command started when ``main``
    prints STARTED (its measurement began) and waited for."""
    others = [subprocess.Popen(command, env=environment, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
              for command in beside]
    try:
        proc = subprocess.Popen(main, env=environment, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        companion = None
        lines = []
        try:
            for line in proc.stdout:
                lines.append(line)
                if alongside is not None and companion is None and line.startswith("STARTED"):
                    companion = subprocess.Popen(alongside)
            proc.wait(timeout=timeout + 30)
        finally:
            if proc.poll() is None:
                proc.kill()
            if companion is not None:
                companion.wait(timeout=timeout + 30)
        stderr = proc.stderr.read()
    finally:
        for proc in others:
            proc.terminate()
        for proc in others:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
    results = [line for line in lines if line.startswith("{")]
    if not results:
        raise RuntimeError(f"messaging floor: the {main[3]} process printed no result ({stderr[-500:]})")
    return json.loads(results[-1])


def _role(role: str, cycles: int, timeout: float, niceness: int, clock_mode: str) -> list[str]:
    return [sys.executable, "-c", ROLE, role, str(cycles), str(timeout), str(niceness), clock_mode]


def _floor_setup(prefix: str) -> tuple[dict, dict]:
    """The environment the graph's nodes get, and the nice values of the roles they stand for."""
    from ..config.graph import load_graph_config
    from ..launcher import node_environment
    environment = node_environment(Path(tempfile.mkdtemp(prefix=prefix)))
    nice = load_graph_config().niceness
    return environment, {"plant": nice.plant, "controller": nice.controller, "passive": nice.recorder}


def measure(cycles: int = 5000, passive_readers: int = 3, timeout: float = 120.0) -> dict:
    """Round trips per second of the contract's critical path with ``passive_readers`` extra
    readers of every stream (the estimator, identification and recorder of the graph)."""
    environment, niceness = _floor_setup("rps3-floor-")

    def command(role):
        return _role(role, cycles, timeout, niceness[role], "lockstep")
    result = _role_result(command("plant"), [command(r) for r in ["controller"] + ["passive"] * passive_readers],
                          environment, timeout)
    rate = result["cycles"] / result["wall"] if result["wall"] > 0 else float("nan")
    return {"round_trips_per_s": rate, "passive_readers": passive_readers, "cycles": result["cycles"]}


def real_time_floor(seconds: float = 20.0, passive_readers: int = 3, timeout: float = 120.0) -> dict:
    """The real-time graph's floor: the plant's 1 kHz wall-clock loop publishing joint_states and
    pressures (real-time QoS) to a controller process that answers each complete sample at once
    with valve_voltages (no computation), ``passive_readers`` more processes reading the streams
    (the estimator, trajectory and recorder of the graph), and in the same run the bare 1 kHz loop
    (no ROS) in a process of its own. Returns both shares of cycles within 1 ms: no graph of
    separate Python processes can do better than this round trip on this machine."""
    import numpy as np
    environment, niceness = _floor_setup("rps3-rt-floor-")
    cycles = int(seconds * 1000)
    with tempfile.TemporaryDirectory(prefix="rps3-bare-") as tmp:
        bare_out = Path(tmp) / "bare.npy"
        bare = [sys.executable, "-c", BARE_LOOP, str(seconds), str(bare_out), str(niceness["plant"])]

        def command(role):
            return _role(role, cycles, timeout + seconds, niceness[role], "real_time")
        result = _role_result(command("plant"),
                              [command(r) for r in ["controller"] + ["passive"] * passive_readers],
                              environment, timeout + seconds, alongside=bare)
        lateness = np.load(bare_out)
    published, answered = np.array(result["published"]), np.array(result["answered"])
    have = (published >= 0) & (answered >= 0)
    latency_us = (answered[have] - published[have]) * 1e-3
    return {"round_trip_share": float(np.sum(latency_us <= 1000.0)) / cycles,
            "bare_loop_share": float(np.mean(lateness <= 1_000_000)),
            "round_trip_p50_us": float(np.percentile(latency_us, 50)) if latency_us.size else float("nan"),
            "round_trip_p99_us": float(np.percentile(latency_us, 99)) if latency_us.size else float("nan"),
            "published": int(np.sum(published >= 0)), "cycles": cycles, "passive_readers": passive_readers}


def publish_cost(cycles: int = 2000, timeout: float = 120.0) -> dict:
    """CPU (us, the publishing thread's) of one publish() of joint_states to one reader process,
    back to back and with a 1 ms sleep before each, as a 1 kHz node publishes: on a virtual
    machine a thread that slept comes back cold, and the same call costs several times more."""
    environment, _ = _floor_setup("rps3-publish-")

    def command(role):
        return _role(role, cycles, timeout, 0, "lockstep")
    return _role_result(command("publisher"), [command("passive")], environment, timeout)


if __name__ == "__main__":      # python -m rps3.benchmarks.messaging_floor
    for readers in (0, 3):
        r = measure(passive_readers=readers)
        print(f"lockstep, {readers} passive readers: {r['round_trips_per_s']:.0f} round trips/s")
    for readers in (0, 3):
        r = real_time_floor(passive_readers=readers)
        print(f"real time, {readers} passive readers: {100 * r['round_trip_share']:.2f} % of cycles answered "
              f"within 1 ms (p50 {r['round_trip_p50_us']:.0f} us, p99 {r['round_trip_p99_us']:.0f} us); "
              f"bare loop {100 * r['bare_loop_share']:.2f} %")


def wake_cost_us(sleeps: int = 2000, period: float = 1e-3) -> float:
    """CPU (us) one thread spends per sleep and wake-up at 1 kHz, on its own account: what an
    idle process pays, before any work, for each message that wakes it (on a virtual machine the
    timer and the wake-up are trapped and costly: measured here 45-125 us, against ~15 us for a
    whole publish to four readers that are already awake)."""
    started = time.thread_time()
    for _ in range(sleeps):
        time.sleep(period)
    return 1e6 * (time.thread_time() - started) / sleeps
