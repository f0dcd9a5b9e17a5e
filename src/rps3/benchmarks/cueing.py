"""``rps3 bench cueing``: telemetry in to valve command, on the real-time graph (prints figures).

Each run starts the real-time graph with live cueing (``--cueing udp:PORT``) and plays the
project's sample drive (rps3.cueing_quality.sample_drive: braking, corners, bumps, a rough road) to
it as UDP packets at their own pace (100 per second), as a sim-rig tool sends them, over and over
until the run ends. The latency is the cueing node's own measurement
(rps3.cueing_input.LiveCueing, its last /diagnostics report in the bag), per packet the guard
accepted, from the packet's arrival at the socket (the kernel's timestamp):

* to the reference computed from it (the node publishes it at once);
* end to end: to the arrival of the valve command that first carried it, at the node's own reader
  of ``valve_voltages`` beside the plant's.

Printed per run, with the controller's count of commands computed on an older reference than
their own (its reference had not arrived: the packet then reached the valves a command later
than counted) and the plant's account of its host stalls; then the median and the spread over
the runs, against issue 16's target (p99 end to end at most 20 ms).
"""
from __future__ import annotations

import socket
import tempfile
import threading
from pathlib import Path

import numpy as np

TARGET_P99_MS = 20.0


def register(subparsers) -> None:
    p = subparsers.add_parser("cueing", help="telemetry-to-valve latency of the real-time graph",
                              description=__doc__,
                              formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=40.0, help="tracking length of each run (wall s)")
    p.add_argument("--controller", default="ARC", choices=("PID", "SMC", "SMC-integral", "ARC", "ARCPI"),
                   help="tracking controller (ARCPI adds a 30 s identification under PID)")
    p.add_argument("--repeats", type=int, default=3, help="runs (median and spread)")
    p.add_argument("--keep", type=Path, default=None, help="keep the runs' bags and logs here")
    p.set_defaults(func=main)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def last_report(bag: Path, node: str) -> dict[str, str]:
    """The values of the last /diagnostics status of ``node`` in the bag ({} if none)."""
    from ..bag import read_messages
    values: dict[str, str] = {}
    for _, _, msg in read_messages(bag, {"/diagnostics"}):
        for status in msg.status:
            if status.name.endswith(node):
                values = {kv.key: kv.value for kv in status.values}
    return values


def run_once(seconds: float, controller: str, run_dir: Path) -> dict:
    """One real-time run fed live telemetry; the cueing node's and the controller's last reports."""
    from rps3_graph.run import RunOptions

    from ..commands.launch import real_time_summary
    from ..config.cueing import load_cueing_config
    from ..cueing_input import play_telemetry
    from ..cueing_quality import sample_drive
    from ..launcher import Platform, run_graph
    port, stop = _free_port(), threading.Event()
    thread = play_telemetry(sample_drive(gravity=load_cueing_config().gravity).samples(), "127.0.0.1", port, stop)
    try:
        outcome = run_graph(RunOptions(clock_mode="real_time", duration=seconds, cueing=f"udp:{port}"),
                            [controller], run_dir, [Platform("", run_dir / "bag")],
                            progress=lambda _: None)
    finally:
        stop.set()
        thread.join(timeout=5)
    return {"cueing": last_report(run_dir / "bag", "trajectory"),
            "controller": last_report(run_dir / "bag", "controller"),
            "stalls": real_time_summary(run_dir / "logs" / "root"), "failed": outcome["failed"],
            "cpu_seconds": outcome["cpu_seconds"], "wall_seconds": outcome["wall_seconds"]}


def _ms(values: dict, key: str) -> float:
    try:
        return float(values[key])
    except (KeyError, ValueError):
        return float("nan")


def main(args) -> int:
    if args.repeats < 1 or not args.seconds > 0.0:
        print("rps3 bench cueing: --repeats >= 1 and --seconds > 0", flush=True)
        return 2
    figures = []
    with tempfile.TemporaryDirectory(prefix="rps3-bench-cueing-") as scratch:
        root = args.keep or Path(scratch)
        for run in range(args.repeats):
            print(f"run {run + 1}/{args.repeats}: real time, {args.controller}, {args.seconds:g} s of "
                  "the sample drive over UDP", flush=True)
            got = run_once(args.seconds, args.controller, root / f"run{run}")
            live, ctl = got["cueing"], got["controller"]
            row = {name: _ms(live, f"latency.{name}") for name in
                   ("reference_p50_ms", "reference_p99_ms", "end_to_end_p50_ms", "end_to_end_p99_ms",
                    "end_to_end_max_ms")}
            figures.append(row)
            print(f"  packets {live.get('latency.end_to_end_samples', 0)} carried to the valves "
                  f"({live.get('latency.without_command', '?')} never answered; "
                  f"{live.get('input.accepted', '?')} accepted, {live.get('udp.received', '?')} received)")
            print(f"  socket -> reference       p50 {row['reference_p50_ms']:7.3f} ms  "
                  f"p99 {row['reference_p99_ms']:7.3f} ms")
            print(f"  socket -> valve command   p50 {row['end_to_end_p50_ms']:7.3f} ms  "
                  f"p99 {row['end_to_end_p99_ms']:7.3f} ms  max {row['end_to_end_max_ms']:7.3f} ms")
            print(f"  commands on an older reference: {ctl.get('live_references_held', '?')} "
                  f"(controller, samples answered {ctl.get('sample', '?')})")
            print(f"  CPU s per node over the {got['wall_seconds']:.0f} s run: "
                  + ", ".join(f"{k} {v:.1f}" for k, v in got["cpu_seconds"].items()))
            for line in got["stalls"]:
                print(f"  {line}")
            if got["failed"]:
                print(f"  nodes that did not stop cleanly: {got['failed']}")
    p99 = np.array([f["end_to_end_p99_ms"] for f in figures])
    p50 = np.array([f["end_to_end_p50_ms"] for f in figures])
    print(f"\nend to end over {len(figures)} runs: p50 median {np.nanmedian(p50):.3f} ms "
          f"(spread {np.nanmin(p50):.3f}-{np.nanmax(p50):.3f}); p99 median {np.nanmedian(p99):.3f} ms "
          f"(spread {np.nanmin(p99):.3f}-{np.nanmax(p99):.3f}); target p99 <= {TARGET_P99_MS:g} ms: "
          + ("met" if np.nanmedian(p99) <= TARGET_P99_MS else "NOT met"))
    return 0
