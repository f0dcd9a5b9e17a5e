"""``rps3 analyze BAG``: Tables 3/4, JSON and figures from a recorded bag alone (no ROS graph).

Reads the bag with rosbags (no rclpy), rebuilds each tracking episode's record from the wire
(desired posture and rods, the plant's ground-truth posture and pressures, measured rods and
pressures, valve voltages, estimates) and runs the same analysis as ``rps3 experiment``
(rps3.experiment.analyse, Eq. 52 over the last 10 s), so a graph run and the in-process runner
print comparable tables. The run's configuration comes from the bag's metadata (custom_data).
A recording a restarted recorder continued in further segments (``BAG.1``, ``BAG.2``...) is read
whole, every segment in order.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from ..bag import BagError, custom_data, read_recording
from ..metrics import WINDOW


def register(subparsers) -> None:
    p = subparsers.add_parser("analyze", help="tables, JSON and figures from a recorded bag",
                              description=__doc__)
    p.add_argument("bag", type=Path, help="bag directory (metadata.yaml + .mcap)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: <bag>/analysis)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=main)


def main(args) -> int:
    try:
        result, stats = analyze_bag(args.bag)
    except BagError as exc:
        print(f"rps3 analyze: {exc}", file=sys.stderr)
        return 2
    out = args.out or (args.bag / "analysis")
    write_outputs(result, stats, out, figures=not args.no_figures)
    return 0


def write_outputs(result, stats: dict, out: Path, figures: bool = True) -> None:
    from .experiment import format_tables, tables_json
    out.mkdir(parents=True, exist_ok=True)
    tables = tables_json([result])
    tables["bag"] = stats
    (out / "tables.json").write_text(json.dumps(tables, indent=1))
    print(format_tables(result))
    print(f"bag: {stats['messages']} messages; every 1 kHz stream complete: {stats['complete']}"
          + ("" if stats["complete"] else f" (missing: {stats['missing']})"))
    if figures:
        from ..figures import write_figures
        for path in write_figures(result, out):
            print(f"rps3 analyze: wrote {path}", file=sys.stderr)
    print(f"rps3 analyze: wrote {out / 'tables.json'}", file=sys.stderr)


# ------------------------------------------------------------------------------------------------
def load_streams(path: Path, namespace: str | None = None) -> tuple[dict, dict]:
    """{topic short name: {stamp_ns: decoded numpy values}} and the run configuration."""
    from rps3_msgs_py import contract as c
    from rps3_msgs_py import convert
    config = custom_data(path).get("rps3_run")
    if config is None:
        raise BagError(f"bag {path}: no rps3_run in metadata.yaml custom_data (not an rps3 run?)")
    ns = config.get("namespace", "/") if namespace is None else namespace
    readers = {c.JOINT_STATES: convert.rod_positions, c.PRESSURES: convert.pressures,
               c.DESIRED: convert.desired, c.ESTIMATES: convert.estimates,
               c.VALVE_VOLTAGES: lambda m: convert.valve_voltages(m, -np.inf, np.inf),
               c.GROUND_TRUTH: convert.ground_truth}
    by_name = {c.full_name(t, ns): t for t in readers}
    latched = {c.full_name(t, ns): t for t in (c.IDENTIFICATION_REPORT, c.TRUE_PARAMETERS, c.INITIAL_PARAMETERS)}
    streams = {t.name: {} for t in readers}
    documents = {t.name: [] for t in latched.values()}
    receive = {}
    count = 0
    # every segment (a restarted recorder continues in <bag>.1, ...): samples are keyed by stamp,
    # so one that two segments both hold (a transient-local replay) counts once
    for topic, log_time, msg in read_recording(path, set(by_name) | set(latched)):
        count += 1
        if topic in by_name:
            t = by_name[topic]
            stamp = convert.stamp_ns(msg)
            streams[t.name][stamp] = readers[t](msg)
            if t is c.VALVE_VOLTAGES:
                receive[stamp] = log_time
        else:
            t = latched[topic]
            documents[t.name].append(msg if t is c.INITIAL_PARAMETERS else json.loads(msg.data))
    return {"streams": streams, "documents": documents, "messages": count, "receive": receive}, config


def analyze_bag(path: Path, namespace: str | None = None):
    """(ExperimentResult, bag statistics) of an rps3 run recorded in ``path``."""
    from rps3_msgs_py import contract as c
    from rps3_msgs_py.run import RunOptions, scenario_of, settings_of
    from ..experiment import ExperimentResult, analyse

    data, config = load_streams(Path(path), namespace)
    options = RunOptions.from_parameters(config["options"])
    settings, scenario = settings_of(options), scenario_of(options)
    platform = settings.platform
    episodes = [c.Episode.from_json(json.dumps(e)) for e in config["episodes"]]
    streams = data["streams"]
    missing = {}
    results, records, identification, ptp = {}, {}, None, None
    real_time_factor = {}
    for episode in episodes:
        stamps = [episode.stamp_ns(k) for k in range(episode.samples)]
        wanted = [c.JOINT_STATES, c.PRESSURES, c.DESIRED, c.VALVE_VOLTAGES, c.GROUND_TRUTH]
        if episode.controller in ("ARC", "ARCPI"):
            wanted.append(c.ESTIMATES)
        for name in (t.name for t in wanted):
            lost = sum(s not in streams[name] for s in stamps)
            if lost:
                missing[f"episode {episode.index} {name}"] = lost
        got = [data["receive"][s] for s in (stamps[0], stamps[-1]) if s in data["receive"]]
        if len(got) == 2 and got[1] > got[0]:
            real_time_factor[episode.index] = (stamps[-1] - stamps[0]) / (got[1] - got[0])
        if episode.phase == "identification":
            identification = _identification(data["documents"], episode)
            continue
        record = _record(episode, stamps, streams, platform, options.clock_mode == "lockstep")
        if record is None:
            continue
        ptp = record.posture_desired.max(axis=0) - record.posture_desired.min(axis=0)
        records[episode.controller] = record
        if record.time[-1] - record.time[0] >= WINDOW:
            results[episode.controller] = analyse(record, ptp, platform, keep_record=10)
    if not records:
        raise BagError(f"bag {path}: no complete tracking episode")
    if not results:
        raise ShortRun(f"bag {path}: every tracking episode is shorter than Eq. (52)'s {WINDOW:g} s "
                       f"window", records)
    tracking = [e for e in episodes if e.phase == "tracking"][0]
    result = ExperimentResult(scenario, tracking.load, float(platform.load(tracking.load).mass),
                              tracking.seed, results, identification, ptp)
    stats = {"messages": data["messages"], "complete": not missing, "missing": missing,
             "episodes": [json.loads(e.to_json()) for e in episodes],
             "real_time_factor": real_time_factor}
    result.records = records
    return result, stats


class ShortRun(BagError):
    """The bag is fine but too short for the tables; ``records`` holds what it contains."""

    def __init__(self, message: str, records: dict):
        super().__init__(message)
        self.records = records


def _record(episode, stamps, streams, platform, lockstep: bool = True):
    from rps3_msgs_py import contract as c
    from ..experiment import TrackingRecord
    needed = [streams[t.name] for t in (c.DESIRED, c.GROUND_TRUTH, c.JOINT_STATES, c.PRESSURES, c.VALVE_VOLTAGES)]
    present = [s for s in stamps if all(s in stream for stream in needed)]
    if len(present) < (len(stamps) if lockstep else 0.1 * len(stamps)):
        return None       # lockstep: an incomplete episode (interrupted run); real time: mostly lost
    stamps = present      # real time: the samples that made it (a late sample is dropped, not waited for)
    desired = [streams[c.DESIRED.name][s] for s in stamps]
    truth = [streams[c.GROUND_TRUTH.name][s] for s in stamps]
    rods = np.array([streams[c.JOINT_STATES.name][s] for s in stamps])
    pressures = [streams[c.PRESSURES.name][s] for s in stamps]
    voltage = np.array([streams[c.VALVE_VOLTAGES.name][s] for s in stamps])
    dt = platform.simulation.control_period
    k_area = platform.cylinder.annulus_area / platform.cylinder.bore_area
    time = np.array([episode.index_of(s) for s in stamps]) * dt
    theta = theta_b = None
    if episode.controller in ("ARC", "ARCPI"):
        est = [streams[c.ESTIMATES.name].get(s) for s in stamps]
        if all(e is not None for e in est) or not lockstep:
            est = [e if e is not None else (np.full((3, 3), np.nan), np.full(3, np.nan)) for e in est]
            theta = np.array([e[0] for e in est])
            theta_b = np.array([e[1] for e in est])
    return TrackingRecord(
        episode.controller, time, np.array([d["posture"] for d in desired]),
        np.array([t["posture"] for t in truth]), np.array([d["position"] for d in desired]), rods,
        voltage, np.array([t["pressure_a"] - k_area * t["pressure_b"] for t in truth]),
        np.array([p[0] for p in pressures]), np.array([p[1] for p in pressures]), theta, theta_b)


def _identification(documents, episode):
    from rps3_msgs_py import contract as c
    from rps3.control.nominal import RigidBodyModel
    from ..experiment import IdentificationOutcome
    report = next((d for d in documents[c.IDENTIFICATION_REPORT.name]
                   if d.get("episode") == episode.index and "estimated" in d), None)
    truth = next((d for d in documents[c.TRUE_PARAMETERS.name] if d.get("episode") == episode.index), None)
    if report is None or truth is None:
        return None
    est = report["estimated"]
    true = {"mass": truth["mass"], "first_moment": truth["first_moment"], "inertia": truth["inertia"],
            "viscous": truth["viscous"], "coulomb": truth["coulomb"], "load": truth["load"]}
    relative = {}
    for key in ("mass", "first_moment", "inertia", "viscous", "coulomb"):
        e, t = np.atleast_1d(est[key]).astype(float), np.atleast_1d(true[key]).astype(float)
        relative[key] = (np.abs(e - t) / np.maximum(np.abs(t), 1e-12)).tolist()
    relative["first_moment_vector"] = float(np.linalg.norm(np.subtract(est["first_moment"], true["first_moment"]))
                                            / np.linalg.norm(true["first_moment"]))
    body = RigidBodyModel(est["mass"], np.array(est["first_moment"]), np.array(est["inertia"]))
    return IdentificationOutcome(est, true, np.array(est["theta0"]), body, est["condition_number"], relative)
