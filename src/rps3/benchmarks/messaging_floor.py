"""The graph's messaging floors: the contract's critical round trip with no computation.

Lockstep: a step is a round trip between processes: the plant publishes joint_states(k) and
pressures(k), the controller answers valve_voltages(k), and only then can the plant step. This
measures how many such round trips per second this machine's middleware allows when nothing is
computed: a "plant" and a "controller" process exchange the contract's messages (same types,
payload sizes and lockstep QoS), while passive processes read the same three streams as the
estimator, the identification node and the recorder do. No real-time factor of the lockstep
graph can exceed round trips per second / 1000; the graph's own figure is compared with it in the
same run (``rps3 bench graph``).

Real time (:func:`real_time_floor`): a process per node of the graph takes and sends that node's
messages the way the node does and computes nothing (:data:`NODE_MIRROR`): the plant's 1 kHz
wall-clock loop, a controller answering each sample at once, the estimator's, trajectory's and
recorder's batches. The share of cycles answered within 1 ms, against a bare 1 kHz loop
(:data:`BARE_LOOP`, no ROS) run at the same time, bounds what the real-time graph of separate
processes can reach, and each process's CPU per sample is the floor of what its node pays for
messages here.
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

WARMUP = 200

class MeasurementHalves:
    """measurement(k) comes as two messages under one stamp (joint_states, pressures): what a
    controller stand-in needs to answer each complete sample once, and to forget a half whose
    other half was lost (best effort)."""
    __slots__ = ("waiting",)

    def __init__(self):
        self.waiting: set[int] = set()

    def complete(self, stamp: int) -> bool:
        """True when ``stamp``'s other half already came (then every older half is dropped)."""
        if stamp not in self.waiting:
            self.waiting.add(stamp)
            return False
        self.waiting = {s for s in self.waiting if s > stamp}
        return True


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
from rps3_graph.node import BATCH_DEPTH, steady_clock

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
    from rps3.benchmarks.messaging_floor import MeasurementHalves
    halves = MeasurementHalves()
    def on_sample(raw):
        stamp = cdr.stamp_ns(raw)
        if halves.complete(stamp):
            ros.set_stamp(command.header, stamp)
            pub_u.publish(serialize_message(command))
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
    pub_rods.publish(stamped(rods, 0))
    pub_p.publish(stamped(pressures, 0))
while not done.done() and time.monotonic() < deadline:
    executor.spin_until_future_complete(done, timeout_sec=0.1)
if role == "plant":
    wall = time.perf_counter() - state["t0"] if state["t0"] else float("nan")
    print(json.dumps({"cycles": state["k"] - WARMUP, "wall": wall}))
""".replace("WARMUP", str(WARMUP))


NODE_MIRROR = r"""
import json, sys, threading, time
import numpy as np
import rclpy
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from rps3_msgs_py import cdr, contract as c, ros
from rps3_graph.node import BATCH_DEPTH, steady_clock
from rps3.scheduling import apply_niceness, real_time_receive_threads, real_time_thread

role, seconds, niceness = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
apply_niceness(niceness)
rclpy.init()
node = rclpy.create_node(f"mirror_{role}")
batch_node = rclpy.create_node(f"mirror_{role}_batch", start_parameter_services=False, enable_rosout=False)
types = {c.DESIRED.name: JointTrajectory}
def publisher(topic):
    return node.create_publisher(types.get(topic.name, JointState), topic.name, ros.topic_qos(topic, "real_time"))
def event(topic, callback):
    node.create_subscription(types.get(topic.name, JointState), topic.name, callback,
                             ros.topic_qos(topic, "real_time"), raw=True)
def batch(topic):
    spec = c.qos_for(topic, "real_time")
    sub = batch_node.create_subscription(types.get(topic.name, JointState), topic.name, lambda raw: None,
                                         ros.qos_profile(c.QosSpec(spec.reliability, spec.durability,
                                                                   max(spec.depth, BATCH_DEPTH))), raw=True)
    def take(limit=None):
        out = []
        with sub.handle:
            while limit is None or len(out) < limit:
                got = sub.handle.take_message(sub.msg_type, True)
                if got is None:
                    break
                out.append(got)
        return out
    return take
def steady_timer(period, callback):
    node.create_timer(period, callback, clock=steady_clock())
state = ros.state_encoder
rods, pressures, truth = state(c.ROD_NAMES), state(c.PRESSURE_NAMES), state(c.GROUND_TRUTH_NAMES)
estimates, valves, desired = state(c.ESTIMATE_NAMES), state(c.VALVE_NAMES), ros.desired_encoder()
zeros = {n: np.zeros(n) for n in (3, 6, len(c.ESTIMATE_NAMES), len(c.GROUND_TRUTH_NAMES))}
SEALED = c.epoch_frame_id(10 ** 18, "0" * 32)          # a command's frame_id, full length
started = threading.Event()
if role == "plant":                 # the real-time loop: commands taken at each deadline, then publish
    pubs = [publisher(t) for t in (c.JOINT_STATES, c.PRESSURES, c.GROUND_TRUTH)]
    take_commands = batch(c.VALVE_VOLTAGES)
    cycles = int(seconds * 1000)
    published = np.full(cycles, -1, dtype=np.int64)
    answered = np.full(cycles, -1, dtype=np.int64)
    def loop():                     # the plant node's priorities: loop 50, receive threads 45
        started.wait()
        real_time_thread(50)
        real_time_receive_threads(45)
        print("STARTED", flush=True)
        deadline = time.monotonic_ns() + c.CONTROL_PERIOD_NS
        for k in range(cycles):
            now = time.monotonic_ns()
            if now < deadline:
                time.sleep((deadline - now) * 1e-9)
            for raw, info in take_commands():        # arrival: the middleware's receive time
                j = cdr.stamp_ns(raw) // c.CONTROL_PERIOD_NS
                if 0 <= j < cycles and answered[j] < 0:
                    answered[j] = info["received_timestamp"]
            if time.monotonic_ns() - deadline < c.CONTROL_PERIOD_NS:   # else: a missed cycle
                stamp = k * c.CONTROL_PERIOD_NS
                published[k] = time.time_ns()
                pubs[0].publish(rods.encode(stamp, position=zeros[3]))
                pubs[1].publish(pressures.encode(stamp, effort=np.full(7, 5e5)))
                pubs[2].publish(truth.encode(stamp, position=zeros[len(c.GROUND_TRUTH_NAMES)]))
            deadline += c.CONTROL_PERIOD_NS
        time.sleep(0.05)
        print(json.dumps({"published": published.tolist(), "answered": answered.tolist()}), flush=True)
    threading.Thread(target=loop, daemon=True).start()
elif role == "controller":          # woken by the measurement; desired and estimates taken when it acts
    pub = publisher(c.VALVE_VOLTAGES)
    take_desired, take_estimates = batch(c.DESIRED), batch(c.ESTIMATES)
    from rps3.benchmarks.messaging_floor import MeasurementHalves
    halves = MeasurementHalves()
    def on_sample(raw):
        if halves.complete(cdr.stamp_ns(raw)):
            take_desired(5)
            take_estimates()
            pub.publish(valves.encode(cdr.stamp_ns(raw), effort=np.full(3, 5.0), frame_id=SEALED))
    event(c.JOINT_STATES, on_sample)
    event(c.PRESSURES, on_sample)
    real_time_thread(40)            # the controller node's priorities: callbacks 40, receive threads 45
elif role == "estimator":           # batches every 10 ms, one estimate per batch
    pub = publisher(c.ESTIMATES)
    takes = [batch(t) for t in (c.JOINT_STATES, c.PRESSURES, c.VALVE_VOLTAGES)]
    def on_batch():
        newest = max((cdr.stamp_ns(raw) for take in takes for raw, _ in take()), default=None)
        if newest is not None:
            pub.publish(estimates.encode(newest, position=zeros[len(c.ESTIMATE_NAMES)]))
    steady_timer(0.01, on_batch)
elif role == "trajectory":          # 100 samples ahead every 100 ms
    pub = publisher(c.DESIRED)
    ahead = [0]
    def on_top_up():
        for k in range(ahead[0], ahead[0] + 100):
            pub.publish(desired.encode(k * c.CONTROL_PERIOD_NS, zeros[6], zeros[6], zeros[6], zeros[6],
                                       k * c.CONTROL_PERIOD_NS))
        ahead[0] += 100
    steady_timer(0.1, on_top_up)
elif role == "recorder":            # every stream, in batches every 10 ms
    takes = [batch(t) for t in c.TOPICS if t.kind == "stream"]
    steady_timer(0.01, lambda: [take() for take in takes])
executor = EventsExecutor()
executor.add_node(node)
if role == "controller":
    real_time_receive_threads(45)
if role == "plant":
    end = time.monotonic() + 30.0
    while time.monotonic() < end and any(p.get_subscription_count() < 1 for p in pubs):
        executor.spin_once(timeout_sec=0.05)
    end = time.monotonic() + 2.0                 # the other readers' discovery
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    started.set()
end = time.monotonic() + seconds + 40.0
while time.monotonic() < end:
    executor.spin_once(timeout_sec=0.1)
"""

MIRROR_ROLES = ("plant", "controller", "estimator", "trajectory", "recorder")


def _role_result(main: list[str], beside: list[list[str]], environment: dict, timeout: float) -> dict:
    """Run the role command ``main`` while the roles ``beside`` run in processes of their own;
    return the JSON result ``main`` printed last."""
    others = [subprocess.Popen(command, env=environment, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
              for command in beside]
    try:
        proc = subprocess.Popen(main, env=environment, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            lines = list(proc.stdout)
            proc.wait(timeout=timeout + 30)
        finally:
            if proc.poll() is None:
                proc.kill()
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


def _role(role: str, cycles: int, timeout: float, niceness: int) -> list[str]:
    return [sys.executable, "-c", ROLE, role, str(cycles), str(timeout), str(niceness)]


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
        return _role(role, cycles, timeout, niceness[role])
    result = _role_result(command("plant"), [command(r) for r in ["controller"] + ["passive"] * passive_readers],
                          environment, timeout)
    rate = result["cycles"] / result["wall"] if result["wall"] > 0 else float("nan")
    return {"round_trips_per_s": rate, "passive_readers": passive_readers, "cycles": result["cycles"]}


def real_time_floor(seconds: float = 20.0, timeout: float = 120.0) -> dict:
    """The real-time graph's floor: a process per node of the graph (MIRROR_ROLES), each taking
    and sending the messages that node takes and sends, the same way (contract QoS, raw, event or
    batch reader as the node has it, the same encoders) and computing nothing: the plant's 1 kHz
    wall-clock loop, a controller that answers each complete measurement at once, the estimator's
    and the recorder's 10 ms batches, the trajectory's 100-sample top-ups. In the same run a bare
    1 kHz loop (no ROS) in a process of its own. Returns the share of cycles answered within 1 ms
    and the bare loop's, and each role's CPU per sample over the steady window ({role: (main
    thread us, other threads us)}, measured from /proc as ``rps3 bench graph`` measures the nodes):
    the floor of what each node pays for its messages on this machine."""
    import numpy as np
    from ..launcher import _stat_cpu_seconds
    environment, niceness = _floor_setup("rps3-rt-floor-")
    niceness = {role: niceness.get(role, niceness["passive"]) for role in MIRROR_ROLES}
    cycles = int(seconds * 1000)

    def command(role):
        return [sys.executable, "-c", NODE_MIRROR, role, str(seconds), str(niceness[role])]

    def cpu(procs):
        out = {}
        for role, proc in procs.items():
            total = _stat_cpu_seconds(Path(f"/proc/{proc.pid}/stat"))
            main = _stat_cpu_seconds(Path(f"/proc/{proc.pid}/task/{proc.pid}/stat"))
            out[role] = (main or 0.0, max((total or 0.0) - (main or 0.0), 0.0))
        return out
    procs = {}
    try:
        for role in MIRROR_ROLES[1:]:
            procs[role] = subprocess.Popen(command(role), env=environment, stdout=subprocess.DEVNULL,
                                           stderr=subprocess.DEVNULL)
        plant = procs["plant"] = subprocess.Popen(command("plant"), env=environment, stdout=subprocess.PIPE,
                                                  stderr=subprocess.PIPE, text=True)
        with tempfile.TemporaryDirectory(prefix="rps3-bare-") as tmp:
            bare_out = Path(tmp) / "bare.npy"
            bare = None
            marks = []
            line = ""
            for line in plant.stdout:
                if line.startswith("STARTED"):
                    bare = subprocess.Popen([sys.executable, "-c", BARE_LOOP, str(seconds), str(bare_out),
                                             str(niceness["plant"])])
                    time.sleep(1.0)
                    marks.append((time.monotonic(), cpu(procs)))
                    time.sleep(max(seconds - 2.0, 0.5))
                    marks.append((time.monotonic(), cpu(procs)))
                elif line.startswith("{"):
                    break
            if bare is None or not line.startswith("{"):
                raise RuntimeError(f"messaging floor: the plant role printed no result ({plant.stderr.read()[-500:]})")
            bare.wait(timeout=seconds + 30)
            lateness = np.load(bare_out)
        result = json.loads(line)
    finally:
        for proc in procs.values():
            proc.terminate()
        for proc in procs.values():
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
    (t0, first), (t1, last) = marks
    samples = (t1 - t0) * 1000.0
    # /proc counts in clock ticks (10 ms) and reads a thread and its process one after the other:
    # a thread that is nearly idle can come out a tick below zero
    per_sample = {role: tuple(max(0.0, 1e6 * (b - a) / samples) for a, b in zip(first[role], last[role]))
                  for role in MIRROR_ROLES}
    published, answered = np.array(result["published"]), np.array(result["answered"])
    have = (published >= 0) & (answered >= 0)
    latency_us = (answered[have] - published[have]) * 1e-3
    return {"round_trip_share": float(np.sum(latency_us <= 1000.0)) / cycles,
            "bare_loop_share": float(np.mean(lateness <= 1_000_000)),
            "round_trip_p50_us": float(np.percentile(latency_us, 50)) if latency_us.size else float("nan"),
            "round_trip_p99_us": float(np.percentile(latency_us, 99)) if latency_us.size else float("nan"),
            "published": int(np.sum(published >= 0)), "cycles": cycles, "cpu_per_sample": per_sample}


def publish_cost(cycles: int = 2000, timeout: float = 120.0) -> dict:
    """CPU (us, the publishing thread's) of one publish() of joint_states to one reader process,
    back to back and with a 1 ms sleep before each, as a 1 kHz node publishes: on a virtual
    machine a thread that slept comes back cold, and the same call costs several times more."""
    environment, _ = _floor_setup("rps3-publish-")

    def command(role):
        return _role(role, cycles, timeout, 0)
    return _role_result(command("publisher"), [command("passive")], environment, timeout)


if __name__ == "__main__":      # python -m rps3.benchmarks.messaging_floor
    for readers in (0, 3):
        r = measure(passive_readers=readers)
        print(f"lockstep, {readers} passive readers: {r['round_trips_per_s']:.0f} round trips/s")
    r = real_time_floor()
    print(f"real time: {100 * r['round_trip_share']:.2f} % of cycles answered within 1 ms (p50 "
          f"{r['round_trip_p50_us']:.0f} us, p99 {r['round_trip_p99_us']:.0f} us); bare loop "
          f"{100 * r['bare_loop_share']:.2f} %; CPU per sample, us: "
          + ", ".join(f"{role} {a:.0f}+{b:.0f}" for role, (a, b) in r["cpu_per_sample"].items()))


def wake_cost_us(sleeps: int = 2000, period: float = 1e-3) -> float:
    """CPU (us) one thread spends per sleep and wake-up at 1 kHz, on its own account: what an
    idle process pays, before any work, for each message that wakes it (on a virtual machine the
    timer and the wake-up are trapped and costly: measured here 45-125 us, against ~15 us for a
    whole publish to four readers that are already awake)."""
    started = time.thread_time()
    for _ in range(sleeps):
        time.sleep(period)
    return 1e6 * (time.thread_time() - started) / sleeps
