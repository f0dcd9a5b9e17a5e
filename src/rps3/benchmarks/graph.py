"""``rps3 bench graph``: the ROS 2 graph's timing, measured (prints figures; asserts nothing).

Real time (the full graph with recorder, plant on the wall clock at 1 kHz): achieved rate, period
jitter p50/p99, sensor-to-command latency p50/p99 (plant publishes sample k -> the command
stamped t_k arrives at the plant), the share of cycles whose command arrived within 1 ms (a
cycle the plant could not even publish counts as missed), CPU per node, and the samples the
recorder lost. In the same run, a bare 1 kHz Python loop (same absolute-deadline sleep and the
same nice value as the plant, no ROS) in its own process gives the floor this machine allows: the share of its cycles
that woke within 1 ms of their deadline. Then the real-time messaging floor
(rps3.benchmarks.messaging_floor.real_time_floor): a process per node that takes and sends that
node's messages the way the node does and computes nothing, against a bare loop of its own run:
what separate Python processes can do before any node computes anything. Each node's CPU per
sample is printed beside its floor's and its core computation in process, with its target (floor
+ 2 x core).

Lockstep (the full graph with recorder): real-time factor (simulated s per wall s while running)
and whether the tracking tables equal the in-process runner's (rps3.experiment) for the same seed;
in the same run, the messaging floor (rps3.benchmarks.messaging_floor): the contract's round trip
between a plant and a controller process with no computation, with and without the three other
readers of the streams, which bounds the real-time factor of a graph of separate processes; the
CPU one thread pays per sleep and wake at 1 kHz; and the CPU of one publish to one reader process,
back to back and after a 1 ms sleep (what a 1 kHz node pays per message on this machine).

Both measured for each process layout (``--layouts``, rps3.config.graph.LAYOUTS), one after the
other in the same run: ``separate``, every node its own process (the contract's graph);
``composed``, every node in one container process (rps3_graph.container); ``plant-apart``, the
plant alone and the rest in one container. The nice values come from the graph configuration; its
``containers`` are replaced by the layout's.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..config.graph import LAYOUTS
from .messaging_floor import BARE_LOOP

def register(subparsers) -> None:
    p = subparsers.add_parser("graph", help="real-time and lockstep figures of the ROS 2 graph",
                              description=__doc__,
                              formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("--real-time-seconds", type=float, default=20.0, help="real-time run length (simulated = wall)")
    p.add_argument("--lockstep-seconds", type=float, default=12.0, help="lockstep tracking length (>= 10 for tables)")
    p.add_argument("--controller", default="ARC", choices=("PID", "SMC", "ARC"),
                   help="tracking controller of both runs (ARCPI would add a 30 s identification)")
    p.add_argument("--skip", choices=("real_time", "lockstep"), default=None)
    p.add_argument("--repeats", type=int, default=3,
                   help="real-time runs per layout (median and spread; single runs vary widely here)")
    p.add_argument("--keep", type=Path, default=None, help="keep the runs' bags and logs here")
    p.add_argument("--layouts", nargs="+", choices=tuple(LAYOUTS), default=list(LAYOUTS),
                   help="process layouts to measure (rps3/config/graph.py LAYOUTS; default all)")
    p.add_argument("--graph-config", type=Path, default=None,
                   help="graph YAML (process nice values; default: the packaged config/graph.yaml)")
    p.add_argument("--profile", type=Path, default=None,
                   help="write one cProfile dump per node process into this directory")
    p.set_defaults(func=main)


def cpu_per_sample(marks, episode: int = 0) -> tuple[dict[str, tuple[float, float]], int]:
    """CPU per simulated sample of each node over the episode's steady part (between its first and
    last progress line: start-up and shutdown excluded), as {label: (main thread us, other threads
    us)}, and the number of samples that window spans."""
    window = [(k, cpu) for _, index, k, cpu in marks if index == episode]
    if len(window) < 2 or window[-1][0] <= window[0][0]:
        return {}, 0
    (k0, first), (k1, last) = window[0], window[-1]
    samples = k1 - k0
    per = {label: tuple(1e6 * (b - a) / samples for a, b in zip(first[label], last[label]))
           for label in last if label in first}
    return per, samples


def print_cpu_per_sample(marks, real_time: bool, episode: int = 0, core: dict | None = None,
                         floor: dict | None = None) -> tuple[float | None, dict]:
    """The CPU budget: what every node costs per sample and what the machine's cores allow at that
    cost whatever the scheduling: lockstep, a real-time factor of at most cores x 1 ms / total CPU
    per sample; real time (one sample per wall ms), the share of the cores the graph needs (returned).
    ``core``: {node: us} of each node's core computation in process (:func:`core_costs`), printed
    beside."""
    per, samples = cpu_per_sample(marks, episode)
    if not per:
        print("  CPU per sample: no steady window (too few progress lines)")
        return None
    total = sum(a + b for a, b in per.values())
    cores = os.cpu_count() or 1
    print(f"  CPU per simulated sample over {samples} steady samples, us (main thread + the "
          f"process's other threads: the middleware's, and the real-time plant's loop):")
    print("    " + ", ".join(f"{label} {a:.0f}+{b:.0f}" for label, (a, b) in per.items()))
    if core:
        print("    their core computation in process (rps3.loop steps): "
              + ", ".join(f"{label} {us:.0f}" for label, us in core.items()))
    ratios = {}
    if floor:
        print("    against each node's floor (a process taking and sending its messages the same way, "
              "computing nothing) and its target (floor + 2 x core):")
        for label in (label for label in per if label in floor):
            spent, least, computed = sum(per[label]), sum(floor[label]), (core or {}).get(label, 0.0)
            ratios[label] = spent / (least + 2 * computed)
            print(f"      {label:10s} {spent:5.0f} us: floor {floor[label][0]:.0f}+{floor[label][1]:.0f}, core "
                  f"{computed:.0f}, above the floor {spent - least:5.0f}; {ratios[label]:.2f} x its target "
                  f"{least + 2 * computed:.0f}")
        least = sum(sum(v) for v in floor.values())
        print(f"    the floor's graph {least:.0f} us per sample: {100 * least / (cores * 1000.0):.0f} % of {cores} cores")
    if real_time:
        print(f"    all nodes {total:.0f} us per sample: {100 * total / (cores * 1000.0):.0f} % of "
              f"{cores} cores at 1 kHz")
        return total / (cores * 1000.0), ratios
    else:
        busiest = max(per, key=lambda label: per[label][0])
        print(f"    all nodes {total:.0f} us per sample: {cores} cores allow at most "
              f"{cores * 1000.0 / total:.2f} x real time, and one process's main thread (one core; "
              f"{busiest} {per[busiest][0]:.0f} us) at most {1000.0 / per[busiest][0]:.2f} x")
        return None, ratios


def core_costs(repeats: int = 2000) -> dict:
    """{node: us per sample} of each node's core computation, in this process: what the
    controller node calls per sample (rps3.loop.SupervisedControllerStep: monitor, watchdogs and
    the ARC step) over a recorded closed loop, the estimator's step of the one loop and the
    plant's step (one 1 ms period); beside them the control law alone (ControllerStep), which no
    node's target uses."""
    import timeit
    from ..config.safety import load_safety_config
    from ..config.scenario import load_scenario
    from ..experiment import Settings, trajectory_for
    from ..loop import ControllerStep, EstimatorStep, SupervisedControllerStep
    from ..plant import Plant
    settings = Settings.default()
    safety = load_safety_config()
    trajectory = trajectory_for(settings, load_scenario("compound").trajectory, 3.0)
    controller = ControllerStep("ARC", settings, trajectory)
    estimator = EstimatorStep("ARC", settings, trajectory)
    plant = Plant(settings.platform, "50kg")
    m = plant.reset(trajectory.posture[0])
    measurements, estimates, u = [], [], None
    for k in range(repeats):                 # a closed loop to replay: the monitor judges real samples
        estimate = estimator.update(k, m, u) if k else estimator.estimate
        u = controller.update(k, m, estimate)
        measurements.append(m)
        estimates.append(estimate)
        m = plant.step(u)
    dt = settings.platform.simulation.control_period

    def supervised() -> float:
        step = SupervisedControllerStep(ControllerStep("ARC", settings, trajectory), safety)
        started = time.thread_time()
        for k, (sample, estimate) in enumerate(zip(measurements, estimates)):
            step.update(k, sample, estimate, trajectory_time=sample.time, estimate_time=sample.time - dt)
        return (time.thread_time() - started) / repeats
    k = iter(range(1, 10 ** 9))
    steps = {"estimator": lambda: estimator.update(next(k) % 2000 + 1, m, u),
             "plant": lambda: plant.step(u),
             "control law": lambda: controller.update(1000, m, estimate)}
    costs = {"controller": 1e6 * min(supervised() for _ in range(3))}
    costs.update({name: 1e6 * min(timeit.repeat(fn, number=repeats, repeat=3)) / repeats
                  for name, fn in steps.items()})
    return costs


def _spread(values, scale: float = 1.0, unit: str = "") -> str:
    if not values:
        return "-"
    v = np.asarray(values, float) * scale
    return f"{np.median(v):.2f}{unit} [{v.min():.2f} - {v.max():.2f}]"


def _pct(values, q) -> float:
    return float(np.percentile(values, q)) if len(values) else float("nan")


def main(args) -> int:
    from ..config.graph import load_graph_config
    args.graph = load_graph_config(args.graph_config)
    # A graph of its own: another graph in the same DDS domain (a test, a second bench) would
    # cross-talk on the same topic names and stall or skew the figures (seen here).
    os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
    args.env = {"RPS3_PROFILE_DIR": str(args.profile.resolve())} if args.profile else {}
    if args.profile:
        args.profile.mkdir(parents=True, exist_ok=True)
    root = args.keep or Path(tempfile.mkdtemp(prefix="rps3-bench-graph-"))
    root.mkdir(parents=True, exist_ok=True)
    log = lambda text: print(f"rps3 bench graph: {text}", file=sys.stderr, flush=True)
    if args.skip != "real_time":
        args.core = core_costs()
        figures = {layout: [] for layout in args.layouts}
        for repeat in range(max(1, args.repeats)):
            for layout in args.layouts:
                figures[layout].append(real_time(args, layout, root / f"{layout}-{repeat}", log,
                                                 reference=layout == args.layouts[0]))
        floors = [f["floor"] for f in figures[args.layouts[0]] if f.get("floor") is not None]
        print(f"\n== real time over {max(1, args.repeats)} runs per layout: commands back within 1 ms, "
              f"median [min - max] ==")
        for layout, runs in figures.items():
            share = [f["share"] for f in runs]
            to_bare = [f["share"] / f["bare"] for f in runs if f.get("bare")]
            line = (f"  {LAYOUT_TITLES[layout]:38s} {_spread(share, 100, '%')}; / bare loop of the "
                    f"same run {_spread(to_bare)}")
            if floors:
                line += f"; / messaging floor {_spread([s / fl for s, fl in zip(share, floors)])}"
            line += f"; CPU {_spread([f['cpu_share'] for f in runs if f['cpu_share']], 100, '% of 2 cores')}"
            print(line)
            ratios = [f["node_ratios"] for f in runs if f.get("node_ratios")]
            if ratios:
                print("    each node's CPU / its target (floor + 2 x core): " + ", ".join(
                    f"{label} {_spread([r[label] for r in ratios if label in r])}" for label in ratios[0]))
    if args.skip != "lockstep":
        for layout in args.layouts:
            lockstep(args, layout, root / layout, log, reference=layout == args.layouts[0])
    print(f"(runs under {root})")
    return 0


def real_time(args, layout: str, root: Path, log, reference: bool) -> None:
    """The real-time figures of one layout; the real-time messaging floor only with
    ``reference`` (the first layout measured)."""
    from ..launcher import Platform, run_graph
    from rps3_graph.run import RunOptions
    from rps3_msgs_py import contract as c
    from ..bag import read_messages
    run = root / "real_time"
    timing = run / "plant_timing.npz"
    run.mkdir(parents=True, exist_ok=True)
    seconds = args.real_time_seconds
    options = RunOptions(clock_mode="real_time", duration=max(seconds, 1.0))
    floor_out = run / "bare_loop.npy"
    plant_niceness = args.graph.niceness.plant     # the floor runs as the plant does
    log(f"real time, {layout}: {args.controller} for {seconds:g} s with recorder; bare 1 kHz loop alongside")
    bare = None

    def progress(text):
        nonlocal bare
        if bare is None and "episode 0:" in text and "%" in text:
            bare = subprocess.Popen([sys.executable, "-c", BARE_LOOP, str(seconds), str(floor_out),
                                     str(plant_niceness)])
    outcome = run_graph(options, [args.controller], run, [Platform("", run / "bag")], timeout=600,
                        node_parameters={c.PLANT_NODE.node_name: {"timing_log": str(timing)}},
                        progress=progress, graph_config=args.graph.with_layout(layout),
                        extra_env=args.env)
    if bare is not None:
        bare.wait(timeout=seconds + 30)
    t = np.load(timing)
    k, pub, cmd = t["k"], t["publish_ns"], t["command_ns"]
    expected = int(k[-1] - k[0]) + 1
    span = (pub[-1] - pub[0]) * 1e-9
    period = np.diff(pub) * 1e-6
    jitter = np.abs(period - 1.0)
    have = cmd > 0
    latency = (cmd[have] - pub[have]) * 1e-6
    on_time = int(np.sum(latency <= 1.0))
    recorded = {}
    for topic, _, msg in read_messages(run / "bag", {"/joint_states", "/valve_voltages"}):
        recorded.setdefault(topic, set()).add(c.stamp_to_ns(msg.header.stamp))
    from rps3_graph.run import RunOptions  # noqa: F401  (the episode grid below)
    config = json.loads(json.dumps(__import__("rps3.bag", fromlist=["custom_data"]).custom_data(run / "bag")["rps3_run"]))
    episode = c.Episode.from_json(json.dumps(config["episodes"][0]))
    published = {episode.stamp_ns(int(i)) for i in k}
    commanded = {episode.stamp_ns(int(i)) for i in k[have]}
    lost_states = len(published - recorded.get("/joint_states", set()))
    lost_commands = len(commanded - recorded.get("/valve_voltages", set()))
    print(f"\n== real time, {LAYOUT_TITLES[layout]}: full graph with recorder, plant at 1 kHz on the wall clock ==")
    print(f"  achieved rate            {len(k) / span:8.1f} Hz ({len(k)} of {expected} samples published; "
          f"{int(t['missed'])} deadlines missed by the plant itself)")
    print(f"  period jitter |T - 1 ms| p50 {_pct(jitter, 50) * 1e3:7.1f} us   p99 {_pct(jitter, 99) * 1e3:8.1f} us")
    print(f"  sensor -> command        p50 {_pct(latency, 50) * 1e3:7.1f} us   p99 {_pct(latency, 99) * 1e3:8.1f} us "
          f"({have.sum()} commands for {len(k)} samples)")
    graph_share = on_time / expected
    print(f"  cycles with the command within 1 ms: {100 * graph_share:6.2f} % of {expected}")
    figures = {"share": graph_share, "bare": None, "floor": None}
    if floor_out.exists():
        wake = np.load(floor_out) * 1e-6
        floor_share = float(np.mean(wake <= 1.0))
        figures["bare"] = floor_share
        print(f"  bare 1 kHz Python loop (floor): {100 * floor_share:6.2f} % of {wake.size} cycles woke within 1 ms "
              f"(lateness p50 {_pct(wake, 50) * 1e3:.1f} us, p99 {_pct(wake, 99) * 1e3:.1f} us, max {wake.max():.1f} ms)")
        print(f"  graph misses beyond the floor: {100 * (floor_share - graph_share):6.2f} % of cycles (target <= 1 %)")
    if reference:
        log("real time: the messaging floor (plant loop and an answering controller, no computation)")
        from .messaging_floor import real_time_floor
        floor = real_time_floor(seconds=seconds)
        figures["floor"] = floor["round_trip_share"]
        args.floor_cpu = floor["cpu_per_sample"]
        print(f"  messaging floor: {100 * floor['round_trip_share']:6.2f} % of {floor['cycles']} cycles answered within "
              f"1 ms by a controller process that computes nothing, beside a process per node doing that node's "
              f"messaging (round trip p50 {floor['round_trip_p50_us']:.0f} us, p99 {floor['round_trip_p99_us']:.0f} us), "
              f"bare loop {100 * floor['bare_loop_share']:.2f} % in the same run: misses "
              f"{100 * (floor['bare_loop_share'] - floor['round_trip_share']):.2f} % beyond it before any node's work")
    wall = outcome["wall_seconds"]
    print("  CPU per node (s of CPU per s of run, startup included): "
          + ", ".join(f"{n} {v / wall:.2f}" for n, v in outcome["cpu_seconds"].items()))
    figures["cpu_share"], figures["node_ratios"] = print_cpu_per_sample(
        outcome["cpu_marks"], real_time=True, core=getattr(args, "core", None),
        floor=getattr(args, "floor_cpu", None) if layout == "separate" else None)
    print(f"  recorder lost: {lost_states} joint_states samples the plant published, "
          f"{lost_commands} commands the plant received (target 0)")
    return figures


LAYOUT_TITLES = {"separate": "a process per node", "composed": "one container process",
                 "plant-apart": "the plant's process and one container"}


def lockstep(args, layout: str, root: Path, log, reference: bool) -> None:
    """The lockstep figures of one layout; the in-process runner, the messaging floor and the
    wake-up cost only with ``reference`` (the first layout measured)."""
    from ..commands.analyze import analyze_bag
    from ..experiment import run_controller
    from ..launcher import Platform, run_graph
    from rps3_graph.run import RunOptions, scenario_of, settings_of
    run = root / "lockstep"
    seconds = max(args.lockstep_seconds, 10.0)
    options = RunOptions(duration=seconds)
    log(f"lockstep, {layout}: {args.controller} for {seconds:g} simulated s with recorder")
    outcome = run_graph(options, [args.controller], run, [Platform("", run / "bag")], timeout=1800,
                        progress=lambda text: None, graph_config=args.graph.with_layout(layout),
                        extra_env=args.env)
    result, stats = analyze_bag(run / "bag")
    graph = result.controllers[args.controller]
    log("lockstep: the same run in process")
    started = time.perf_counter()
    settings, scenario = settings_of(options), scenario_of(options)
    ref = run_controller(args.controller, settings, scenario, keep_record=False)
    in_process_wall = time.perf_counter() - started
    same = graph.errors == ref.errors and graph.rail_share == ref.rail_share and graph.ripple == ref.ripple
    rtf = stats["real_time_factor"].get(0, float("nan"))
    print(f"\n== lockstep, {LAYOUT_TITLES[layout]}: full graph with recorder, {seconds:g} s of {args.controller} ==")
    print(f"  real-time factor         {rtf:6.2f} (target >= 1.5; simulated s per wall s while the episode ran)")
    if reference:
        log("lockstep: the messaging floor (plant and controller round trip, no computation)")
        from .messaging_floor import measure, publish_cost, wake_cost_us
        bare = measure(passive_readers=0)
        floor = measure(passive_readers=3)
        wake = wake_cost_us()
        publish = publish_cost()
        print(f"  messaging floor          {floor['round_trips_per_s'] / 1000:6.2f} (the contract's round trip between "
              f"two processes alone, no computation, {floor['passive_readers']} passive reader processes: "
              f"{floor['round_trips_per_s']:.0f} round trips/s; {bare['round_trips_per_s']:.0f} with none)")
        print(f"  wake-up cost             {wake:6.1f} us CPU per sleep and wake of one thread at 1 kHz (paid by "
              f"every idle process a message wakes, before any work)")
        print(f"  publish cost             {publish['paced_us']:6.1f} us CPU per joint_states publish to one reader "
              f"process at 1 kHz (a 1 ms sleep before each), {publish['back_to_back_us']:.1f} us back to back")
    print(f"  whole run                {outcome['wall_seconds']:.1f} s wall (process start-up and shutdown included)")
    print(f"  every 1 kHz stream complete in the bag: {stats['complete']}")
    print(f"  tables equal to the in-process runner's (same seed): {same}")
    for axis in ("roll", "pitch", "heave"):
        g, r = graph.errors[axis], ref.errors[axis]
        print(f"    {axis:6s} e_rms graph {g['e_rms']:.6g}  in-process {r['e_rms']:.6g}   "
              f"e_F graph {g['e_F']:.6g}  in-process {r['e_F']:.6g}")
    print(f"  in-process runner: {seconds / in_process_wall:.2f} x real time")
    print("  CPU per node (s): " + ", ".join(f"{n} {v:.1f}" for n, v in outcome["cpu_seconds"].items()))
    print_cpu_per_sample(outcome["cpu_marks"], real_time=False)
