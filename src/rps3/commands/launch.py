"""``rps3 launch``: the ROS 2 graph as separate processes, the paper's protocol, a recorded bag.

Brings up plant, trajectory, estimator, controller, identification, sequencer and recorder (one
set per platform), runs the episodes (identification under PID when ARCPI is asked for, then
tracking per controller), shows progress, records ``bags/<run>/`` (metadata.yaml v9 + MCAP), then
analyses the bag exactly as ``rps3 analyze`` does (Tables 3/4, tables.json, figures).

Clocks: ``--clock lockstep`` (default; repeatable, equal to ``rps3 experiment`` for the same
seed) or ``--clock real_time`` (the plant on the wall clock at 1 kHz, holding the last command).
Ctrl-C or a node that dies stops every process (SIGINT, then SIGTERM, SIGABRT and SIGKILL per process
group) and still leaves a readable bag.

Processes: every node its own process (the default), or ``--layout composed``: every node of a
platform in one container process (rps3_graph.container; same topics, bag and tables; in
lockstep about 3x faster on a 2-core VM, docs/benchmarks.md; a crash takes the whole
container), or ``--layout plant-apart``: the plant alone, the rest in one container. In real
time a process per node does best here (docs/real-time.md). Any other grouping: ``containers`` in ``--graph-config``.

``--cueing FILE`` (issue 16): the tracking episodes follow the motion cueing of a telemetry file
(``rps3 cueing`` runs the same cueing offline, with its quality figures) instead of the scenario's
trajectory; every node computes the cued trajectory from the file as it computes a scenario's, so
lockstep, real time and every controller run as with a scenario. ``--cueing udp:PORT`` (real time,
with ``--duration``): live telemetry; the cueing node (rps3_controller.cueing_node) takes the
trajectory node's place and the controller follows each reference as it arrives.

``--fault-scenario NAME|YAML`` (issue 5) has the plant node apply a fault scenario of
``rps3 faults`` (src/rps3/config/faults/) in every tracking episode, times from the episode's
start; it is checked before any process starts (lockstep refuses a position dropout, and node
kills are not the plant's to do).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from ..config.graph import LAYOUTS


def add_run_arguments(p, controllers_default=("ARCPI",)) -> None:
    p.add_argument("--scenario", default="compound", help="scenario name or YAML path")
    p.add_argument("--controllers", nargs="+", default=list(controllers_default),
                   choices=("PID", "SMC", "ARC", "ARCPI"), metavar="NAME",
                   help="tracking episodes in order (ARCPI adds the identification first)")
    p.add_argument("--duration", type=float, default=0.0, help="tracking duration in s (0: the scenario's)")
    p.add_argument("--identification-duration", type=float, default=0.0,
                   help="identification excitation in s (0: the scenario's)")
    p.add_argument("--load", default="", help="plant load (default: the scenario's)")
    p.add_argument("--seed", type=int, default=-1, help="sensor-noise seed (default: the scenario's)")
    p.add_argument("--model", choices=("rigid-body", "paper"), default="rigid-body",
                   help="controllers' model (as rps3 experiment)")
    p.add_argument("--clock", choices=("lockstep", "real_time"), default="lockstep")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--namespace", default="", help="run the platform under this namespace")
    group.add_argument("--platforms", type=int, default=1, help="N platforms at once, namespaces p1..pN")
    p.add_argument("--bags", type=Path, default=Path("bags"), help="where the run's bag directory goes")
    p.add_argument("--name", default="", help="run name (default: <scenario>_<time>)")
    p.add_argument("--timeout", type=float, default=0.0, help="give up after this many wall s (0: none)")
    p.add_argument("--out", type=Path, default=None, help="analysis folder (default: <run>/analysis)")
    p.add_argument("--no-analysis", action="store_true", help="record only")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--layout", choices=tuple(LAYOUTS), default=None,
                   help="which nodes share a process: separate (a process each), composed (one "
                        "container), plant-apart (default: the graph YAML's containers, none)")
    p.add_argument("--graph-config", type=Path, default=None,
                   help="graph YAML: nice values and containers (default: the packaged config/graph.yaml)")


def register(subparsers) -> None:
    p = subparsers.add_parser("launch", help="bring up the ROS 2 graph and run the experiment on it",
                              description=__doc__,
                              formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    add_run_arguments(p)
    p.add_argument("--cueing", default="", metavar="FILE|udp:PORT",
                   help="tracking follows the motion cueing of this telemetry file (.csv, or a bag "
                        "of sensor_msgs/Imu; rps3 cueing --help) instead of the scenario's "
                        "trajectory, --duration defaulting to the file's; or of live UDP telemetry "
                        "(real time, --duration required)")
    p.add_argument("--fault-scenario", default="", metavar="NAME|YAML",
                   help="fault scenario the plant applies in each tracking episode (packaged name "
                        "from src/rps3/config/faults/ or a YAML path; default: none)")
    p.set_defaults(func=main)


def _log(text: str) -> None:
    print(f"rps3 launch: {text}", file=sys.stderr, flush=True)


def platforms_of(args, run_dir: Path):
    from ..launcher import Platform
    if args.platforms > 1:
        names = [f"p{i + 1}" for i in range(args.platforms)]
    else:
        names = [args.namespace.strip("/")]
    return [Platform(ns, run_dir / (f"bag_{ns}" if ns else "bag")) for ns in names]


def main(args) -> int:
    from rps3_msgs_py import contract as c
    from rps3_graph.run import RunOptions, scenario_of, settings_of
    from ..config.graph import load_graph_config
    from ..launcher import LaunchError, run_graph

    if args.platforms < 1:
        print("rps3 launch: --platforms must be >= 1", file=sys.stderr)
        return 2
    cueing = getattr(args, "cueing", "")            # launch's options, not demo's
    fault_scenario = getattr(args, "fault_scenario", "")
    options = RunOptions(scenario=args.scenario, clock_mode=args.clock, duration=args.duration,
                         identification_duration=args.identification_duration,
                         rigid_body=args.model == "rigid-body", load=args.load, seed=args.seed,
                         cueing=(str(Path(cueing).resolve()) if cueing and
                                 not cueing.startswith("udp:") else cueing))
    try:
        graph_config = load_graph_config(args.graph_config)
        if args.layout:
            graph_config = graph_config.with_layout(args.layout)
        scenario = scenario_of(options)          # refuse bad configuration before any process starts
        settings_of(options).platform.load(scenario.load)
        if fault_scenario:
            from ..fault_suite import load_plant_faults
            load_plant_faults(fault_scenario, options.clock_mode == "lockstep")
            fault_scenario = str(Path(fault_scenario).resolve()) if Path(fault_scenario).suffix else fault_scenario
    except ValueError as exc:
        print(f"rps3 launch: {exc}", file=sys.stderr)
        return 2
    name = args.name or f"{Path(args.scenario).stem}_{time.strftime('%Y%m%d-%H%M%S')}"
    run_dir = args.bags / name
    if run_dir.exists():
        print(f"rps3 launch: {run_dir} already exists (choose another --name)", file=sys.stderr)
        return 2
    platforms = platforms_of(args, run_dir)
    count = len(graph_config.processes())
    layout = ("a process per node" if not graph_config.containers else
              f"{count} process{'es' if count > 1 else ''} per platform")
    _log(f"{len(platforms)} platform(s), clock {args.clock}, controllers {' '.join(args.controllers)}, "
         f"{layout}; run directory {run_dir}")
    started = time.monotonic()
    try:
        plant_parameters = {c.PLANT_NODE.node_name: {"fault_scenario": fault_scenario}} if fault_scenario else None
        outcome = run_graph(options, args.controllers, run_dir, platforms,
                            timeout=args.timeout or None, node_parameters=plant_parameters, progress=_log,
                            graph_config=graph_config)
    except KeyboardInterrupt:
        _log(f"interrupted: every node stopped; the bag(s) under {run_dir} hold what was recorded")
        return 130
    except LaunchError as exc:
        _log(f"failed: {exc}")
        return 1
    _log(f"graph done in {time.monotonic() - started:.1f} s; CPU s per node: "
         + ", ".join(f"{k} {v:.1f}" for k, v in outcome["cpu_seconds"].items()))
    if outcome["failed"]:
        _log(f"nodes that did not stop cleanly: {outcome['failed']}")
    if options.clock_mode == "real_time":
        for platform in platforms:
            for line in real_time_summary(run_dir / "logs" / (platform.namespace or "root")):
                _log(line.replace("plant:", f"/{platform.namespace}" if platform.namespace else "", 1).strip())
    if args.no_analysis:
        return 0 if not outcome["failed"] else 1
    from .analyze import ShortRun, analyze_bag, write_outputs
    for platform in platforms:
        out = args.out or (run_dir / "analysis")
        if platform.namespace:
            out = out / platform.namespace
        try:
            result, stats = analyze_bag(platform.bag)
        except ShortRun as exc:
            _log(f"{exc}; no tables")
            continue
        if platform.namespace:
            print(f"\n#### platform /{platform.namespace}")
        write_outputs(result, stats, out, figures=not args.no_figures)
        rtf = stats.get("real_time_factor", {})
        if rtf:
            _log("real-time factor per episode: " + ", ".join(f"{k}: {v:.2f}" for k, v in rtf.items()))
    return 0 if not outcome["failed"] else 1


def real_time_summary(log_dir: Path) -> list[str]:
    """The plant's (or driver's) closing account of its real-time loop: host stalls and the
    watchdog trips they explain (rps3_plant.plant_node.REAL_TIME_SUMMARY), from every log of it
    (a container's log holds it too)."""
    lines = []
    for log in sorted(log_dir.glob("*.log")):
        try:
            text = log.read_text(errors="replace")
        except OSError:
            continue
        lines += [line for line in text.splitlines() if line.startswith("plant: real time:")]
    return lines
