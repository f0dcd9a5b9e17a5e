"""``rps3 analyze BAG``: Tables 3/4, JSON and figures from a recorded bag alone (no ROS graph).

Reads the bag from its bytes (rps3.bag_repair: a damaged chunk is skipped, the rest is read) and
decodes with rosbags (no rclpy), rebuilds each tracking episode's record from the wire (desired
posture and rods, the plant's ground-truth posture and pressures, measured rods and pressures,
valve voltages, estimates) and runs the same analysis as ``rps3 experiment``
(rps3.experiment.analyse, Eq. 52 over the last 10 s), so a graph run and the in-process runner
print comparable tables. What is not the run's is left out and named, one line per topic and
reason (:func:`load_streams`): a damaged chunk's messages, malformed or non-finite ones, stamps
off an episode's grid or outside every episode, a second writer's; the tables are then computed
from what is left, and say so. The run's configuration comes from the bag (the MCAP file's rps3
metadata record, else metadata.yaml's custom_data). A recording a restarted recorder continued in
further segments (``BAG.1``, ``BAG.2``...) is read whole, every segment in order.
"""
from __future__ import annotations

import bisect
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from ..bag import BagError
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
        for line in getattr(exc, "left_out", []):
            print(f"rps3 analyze: {line}", file=sys.stderr)
        print(f"rps3 analyze: {exc}", file=sys.stderr)
        return 2
    out = args.out or (args.bag / "analysis")
    try:
        write_outputs(result, stats, out, figures=not args.no_figures)
    except OSError as exc:
        print(f"rps3 analyze: --out {out}: cannot write there ({exc.strerror or exc})", file=sys.stderr)
        return 2
    return 0


def write_outputs(result, stats: dict, out: Path, figures: bool = True) -> None:
    from .experiment import format_tables, tables_json
    out.mkdir(parents=True, exist_ok=True)
    tables = tables_json([result])
    tables["bag"] = stats
    (out / "tables.json").write_text(json.dumps(tables, indent=1))
    for line in stats.get("damage_notes", []) + stats.get("left_out", []):
        print(f"rps3 analyze: {line}")
    print(format_tables(result))
    print(f"bag: {stats['messages']} messages; every 1 kHz stream complete: {stats['complete']}"
          + ("" if stats["complete"] else f" (missing: {stats['missing']})"))
    if stats.get("idle"):
        print("bag: the plant's stream outside the episodes (real time: from start-up and between "
              "episodes, not analysed): " + ", ".join(f"{n} {topic}" for topic, n in stats["idle"].items()))
    if stats.get("left_out"):
        print(f"tables computed from what is left: {len(stats['left_out'])} kinds of message left out (above)")
    for name, report in getattr(result, "cueing", {}).items():
        print(f"cueing, {name}: vehicle against the cued reference, then against the posture reached "
              f"(perceived correlation / rms error per channel)")
        for channel, cued in report["cued"]["channels"].items():
            reached = report["reached"][channel]
            print(f"  {channel:4s}  cued {cued['perceived_correlation']:6.3f} / {cued['perceived_rms_error']:.4f}"
                  f"   reached {reached['perceived_correlation']:6.3f} / {reached['perceived_rms_error']:.4f}")
    if figures:
        from ..figures import write_figures
        from .cueing import plot
        paths = write_figures(result, out)
        for name, r in getattr(result, "cueing", {}).items():
            paths.append(plot(out / f"cueing_{name}.png", r["geom"], r["cfg"], r["dt"], r["run"], r["posture"]))
        for path in paths:
            print(f"rps3 analyze: wrote {path}", file=sys.stderr)
    print(f"rps3 analyze: wrote {out / 'tables.json'}", file=sys.stderr)


# ------------------------------------------------------------------------------------------------
class LeftOut:
    """Messages the analysis did not use, counted per (topic, reason), with the first example's
    detail: each becomes one line of the output, so a bag that holds a foreign writer's messages,
    malformed ones or damaged chunks is analysed from what is left and says what that was."""

    def __init__(self):
        self._entries: dict[tuple[str, str], list] = {}      # (topic, reason) -> [count, detail]
        self.notes: list[str] = []        # damage that cost no message (a CRC outside the chunks...)

    def add(self, topic: str, reason: str, detail: str = "", count: int | None = 1) -> None:
        """``count`` None: an unknown number (what follows a file's end)."""
        entry = self._entries.setdefault((topic, reason), [0, detail])
        entry[0] = None if count is None or entry[0] is None else entry[0] + count

    def __bool__(self) -> bool:
        return bool(self._entries)

    def lines(self) -> list[str]:
        return [f"left out {topic}: "
                + ("" if count is None else f"{count} message{'s' if count != 1 else ''}, ")
                + reason + (f" ({detail})" if detail else "")
                for (topic, reason), (count, detail) in self._entries.items()]


def _damage_left_out(checks, topics: set, left_out: LeftOut) -> None:
    """One entry per topic the analysis reads (``topics``) and damaged place of every segment (what
    the file's index says was lost there), one per segment for what no index accounts for (a file
    cut short), and a note for damage that cost no message."""
    for check in checks:
        origin = check.time_range[0] if check.time_range else None
        for scan in check.scans:
            for damage in scan.damage:
                where = f"{scan.path.name} at byte {damage.offset}"
                span = ""
                if damage.first_ns is not None and origin is not None:
                    span = (f"log time {(damage.first_ns - origin) / 1e9:.3f}-"
                            f"{(damage.last_ns - origin) / 1e9:.3f} s into {check.path.name}")
                for topic, n in sorted(damage.lost.items()):
                    if topic not in topics:
                        continue            # not read by the analysis
                    left_out.add(topic, f"unreadable: {damage.reason.split(' (')[0]} in {where}", span, n)
                if damage.fatal:
                    left_out.add(scan.path.name, f"every message from byte {damage.offset} on is unreadable: "
                                                 f"{damage.reason}", "", None)
                elif not damage.lost:
                    left_out.notes.append(f"{scan.path.name}: damaged, no message lost: {damage.describe(origin)}")


def _decoded_config(path: Path) -> dict:
    from ..bag_repair import bag_custom_data
    config = bag_custom_data(path).get("rps3_run")
    if not isinstance(config, dict):
        raise BagError(f"bag {path}: no rps3_run in its run configuration (metadata.yaml custom_data or the "
                       f"file's rps3 metadata record): not an rps3 run?")
    return config


def load_streams(path: Path, namespace: str | None = None) -> tuple[dict, dict]:
    """{topic short name: {stamp_ns: decoded numpy values}}, the documents, what was left out
    (:class:`LeftOut`) and the run configuration.

    Reads every segment tolerantly (rps3.bag_repair.read_recording_checked): a damaged chunk's
    messages are named and the rest is read. A 1 kHz message is used only if it decodes, follows
    the contract's layout (finite values: rps3_msgs_py.convert) and is stamped on the 1 ms grid of
    one of the run's episodes (estimates: also the initial estimate at t_-1); a sample for which
    differing messages arrived (a second writer) keeps the one from its stream's writer - the
    frame_id (valve_voltages: the controller's epoch) of the stream's neighbouring undisputed
    samples - and none when that does not single one out. The same message twice (a transient-local
    replay both segments hold) counts once.
    """
    from rosbags.typesys import Stores, get_typestore
    from rps3_msgs_py import contract as c
    from rps3_msgs_py import convert
    from ..bag_repair import read_recording_checked
    config = _decoded_config(path)
    ns = config.get("namespace", "/") if namespace is None else namespace
    if not isinstance(ns, str):
        raise BagError(f"bag {path}: run configuration rps3_run.namespace = {ns!r}: must be a string")
    episodes = _episodes(path, config)
    readers = {c.JOINT_STATES: _physical(convert.rod_positions, "joint_states.position", ROD_LIMIT),
               c.PRESSURES: _physical(convert.pressures, "pressures.effort", PRESSURE_LIMIT),
               c.DESIRED: convert.desired, c.ESTIMATES: convert.estimates,
               c.VALVE_VOLTAGES: _valve_command,
               c.GROUND_TRUTH: _ground_truth, c.VEHICLE_MOTION: convert.vehicle_motion}
    by_name = {c.full_name(t, ns): t for t in readers}
    latched = {c.full_name(t, ns): t for t in (c.IDENTIFICATION_REPORT, c.TRUE_PARAMETERS, c.INITIAL_PARAMETERS)}
    candidates = {t.name: {} for t in readers}      # stream -> stamp -> {digest: (values, frame_id, log_time)}
    documents = {t.name: [] for t in latched.values()}
    left_out = LeftOut()
    idle = {}
    store = get_typestore(Stores.ROS2_JAZZY)
    checks = []
    count = 0
    for topic, log_time, raw, type_name in read_recording_checked(path, set(by_name) | set(latched), checks):
        count += 1
        t = latched.get(topic) or by_name[topic]
        if type_name != t.type:
            left_out.add(topic, f"of type {type_name or '(schema lost)'}, not the contract's {t.type}")
            continue
        try:
            msg = store.deserialize_cdr(raw, type_name)
        except Exception as exc:          # rosbags raises several kinds on a bad buffer
            left_out.add(topic, f"undecodable as {type_name}", f"e.g. {type(exc).__name__}: {_one_line(exc)}")
            continue
        if topic in latched:
            if t is c.INITIAL_PARAMETERS:
                documents[t.name].append(msg)
                continue
            try:
                document = json.loads(msg.data)
                if not isinstance(document, dict):
                    raise ValueError(f"a JSON {type(document).__name__}, not an object")
            except ValueError as exc:
                left_out.add(topic, "not a JSON object", f"e.g. {_one_line(exc)[:80]}")
                continue
            documents[t.name].append(document)
            continue
        try:
            values = readers[t](msg)
            stamp = convert.stamp_ns(msg)
        except (convert.MessageLayoutError, AttributeError, TypeError, ValueError) as exc:
            left_out.add(topic, "malformed (contract layout or a value not finite)", f"e.g. {_one_line(exc)}")
            continue
        reason = _stamp_problem(stamp, episodes, t is c.ESTIMATES)
        if reason == OUTSIDE and t in (c.JOINT_STATES, c.PRESSURES) and stamp % c.CONTROL_PERIOD_NS == 0:
            idle[t.name] = idle.get(t.name, 0) + 1      # a real-time driver's samples between episodes
            continue
        if reason:
            left_out.add(topic, reason, f"e.g. stamp {stamp} ns")
            continue
        digest = hashlib.blake2b(raw, digest_size=16).digest()     # the same message twice counts once
        candidates[t.name].setdefault(stamp, {}).setdefault(digest, (values, msg.header.frame_id, log_time))
    _damage_left_out(checks, set(by_name) | set(latched), left_out)
    streams, receive = {}, {}
    _growing_epochs(c.full_name(c.VALVE_VOLTAGES, ns), candidates[c.VALVE_VOLTAGES.name], left_out)
    for t in readers:
        kept = _single_writer(c.full_name(t, ns), candidates[t.name], left_out)
        streams[t.name] = {stamp: values for stamp, (values, _, _) in kept.items()}
        if t is c.VALVE_VOLTAGES:
            receive = {stamp: log_time for stamp, (_, _, log_time) in kept.items()}
    return {"streams": streams, "documents": documents, "messages": count, "receive": receive,
            "left_out": left_out, "episodes": episodes, "idle": idle}, config


def _episodes(path: Path, config: dict) -> list:
    from rps3_msgs_py import contract as c
    try:
        return [c.Episode.from_json(json.dumps(e)) for e in config["episodes"]]
    except (KeyError, TypeError, ValueError) as exc:
        raise BagError(f"bag {path}: run configuration rps3_run.episodes: {_one_line(exc)}") from None


def _one_line(exc: Exception) -> str:
    text = str(exc) if not isinstance(exc, KeyError) else f"missing key {exc}"
    return text.splitlines()[0] if text else type(exc).__name__


OUTSIDE = "stamp outside every episode of the run"


def _stamp_problem(stamp: int, episodes, initial_allowed: bool) -> str:
    """Why a 1 kHz message's stamp is no sample of the run ("" when it is one)."""
    from rps3_msgs_py import contract as c
    for episode in episodes:
        first = episode.start_ns - (c.CONTROL_PERIOD_NS if initial_allowed else 0)
        if first <= stamp <= episode.end_ns:
            if (stamp - episode.start_ns) % c.CONTROL_PERIOD_NS:
                return f"stamp off the 1 ms grid of episode {episode.index}"
            return ""
    return OUTSIDE


# What no sensor or simulator of a pneumatic seat gives, whatever its configuration: a rod 1 m
# from mid-stroke, a pressure outside 0-100 bar absolute. A message beyond them is a foreign
# writer's garbage, left out as malformed.
ROD_LIMIT = (-1.0, 1.0)
PRESSURE_LIMIT = (0.0, 1e7)


def _within(values, limits, field: str) -> None:
    from rps3_msgs_py import convert
    flat = np.concatenate([np.ravel(v) for v in values]) if isinstance(values, tuple) else np.ravel(values)
    low, high = limits
    if flat.size and not (low <= flat.min() and flat.max() <= high):
        raise convert.MessageLayoutError(f"{field}: a value outside {low:g} to {high:g} (SI)")


def _physical(read, field: str, limits):
    def checked(msg):
        values = read(msg)
        _within(values, limits, field)
        return values
    return checked


def _ground_truth(msg) -> dict:
    from rps3_msgs_py import convert
    truth = convert.ground_truth(msg)
    _within(truth["rod_position"], ROD_LIMIT, "ground_truth.rod_position")
    _within((truth["pressure_a"], truth["pressure_b"]), PRESSURE_LIMIT, "ground_truth.pressure")
    return truth


def _valve_command(msg) -> np.ndarray:
    """valve_voltages -> u (3,) V, any voltage (the analysis reports rails, it does not refuse
    them); the frame_id must carry the controller's epoch (contract.epoch_of)."""
    from rps3_msgs_py import contract as c
    from rps3_msgs_py import convert
    c.epoch_of(msg.header.frame_id)
    return convert.valve_voltages(msg, -np.inf, np.inf)


def _growing_epochs(topic: str, by_stamp: dict, left_out: LeftOut) -> None:
    """Remove from ``by_stamp`` the valve commands that are not the controller's by its epochs.

    The controller's epochs never decrease along the run (contract: a re-initialisation or a
    restarted controller only raises them), so its commands, in stamp order, are the longest run
    of non-decreasing epochs; a command outside it is another writer's, whether it duplicates a
    sample or fills a gap the controller left (real time), whatever epoch it claims.
    """
    from rps3_msgs_py import contract as c
    entries = sorted(((stamp, log_time, c.epoch_of(frame), digest)
                      for stamp, messages in by_stamp.items()
                      for digest, (_, frame, log_time) in messages.items()))
    kept = _longest_non_decreasing([epoch for _, _, epoch, _ in entries])
    for i, (stamp, _, epoch, digest) in enumerate(entries):
        if i in kept:
            continue
        del by_stamp[stamp][digest]
        if not by_stamp[stamp]:
            del by_stamp[stamp]
        left_out.add(topic, "another writer's: its epoch breaks the controller's non-decreasing epochs",
                     f"e.g. stamp {stamp} ns, epoch {epoch}")


def _longest_non_decreasing(values: list) -> set:
    """Indices of one longest non-decreasing subsequence of ``values`` (patience sorting, n log n)."""
    tails, tail_index, previous = [], [], [-1] * len(values)
    for i, value in enumerate(values):
        j = bisect.bisect_right(tails, value)
        if j == len(tails):
            tails.append(value)
            tail_index.append(i)
        else:
            tails[j] = value
            tail_index[j] = i
        previous[i] = tail_index[j - 1] if j else -1
    out, i = set(), tail_index[-1] if tail_index else -1
    while i >= 0:
        out.add(i)
        i = previous[i]
    return out


def _single_writer(topic: str, by_stamp: dict, left_out: LeftOut) -> dict:
    """{stamp: (values, frame_id, log_time)}, one message per sample: where differing messages
    arrived for one sample, the one whose frame_id is that of the nearest undisputed samples (the
    stream's own writer); none when that does not single one out."""
    stamps = sorted(by_stamp)
    undisputed = [s for s in stamps if len(by_stamp[s]) == 1]
    frame_of = {s: next(iter(by_stamp[s].values()))[1] for s in undisputed}
    out = {s: next(iter(by_stamp[s].values())) for s in undisputed}
    for stamp in stamps:
        messages = by_stamp[stamp]
        if len(messages) == 1:
            continue
        i = bisect.bisect_left(undisputed, stamp)
        neighbours = [undisputed[j] for j in (i - 1, i) if 0 <= j < len(undisputed)]
        frames = {frame_of[s] for s in neighbours}
        own = [m for m in messages.values() if len(frames) == 1 and m[1] in frames]
        if len(own) == 1:
            out[stamp] = own[0]
            foreign = next(m[1] for m in messages.values() if m is not own[0])
            left_out.add(topic, "a second writer's: another message for a sample its writer sent, with "
                                "another frame_id", f"e.g. stamp {stamp} ns, frame_id {foreign!r}",
                         len(messages) - 1)
        else:
            left_out.add(topic, "differing messages for one sample, none of them told apart as its "
                                "writer's (a second writer, or a restarted one): the sample is left out",
                         f"e.g. stamp {stamp} ns", len(messages))
    return out


def analyze_bag(path: Path, namespace: str | None = None):
    """(ExperimentResult, bag statistics) of an rps3 run recorded in ``path``."""
    from rps3_msgs_py import contract as c
    from rps3_graph.run import RunOptions, scenario_of, settings_of
    from ..experiment import ExperimentResult, analyse

    data, config = load_streams(Path(path), namespace)
    try:
        options = RunOptions.from_parameters(config["options"])
        settings, scenario = settings_of(options), scenario_of(options)
    except (AttributeError, KeyError, TypeError, ValueError, OSError) as exc:
        raise BagError(f"bag {path}: run configuration rps3_run.options: {_one_line(exc)}") from None
    platform = settings.platform
    episodes = data["episodes"]
    streams = data["streams"]
    left_out = data["left_out"]
    # lockstep: every sample of an episode is in a whole bag, so a gap means the run was cut short;
    # once the analysis has left messages out (damage, a second writer, malformed ones), the
    # episode is analysed from the samples left, as in real time
    every_sample = options.clock_mode == "lockstep" and not left_out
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
            try:
                identification = _identification(data["documents"], episode)
            except (KeyError, TypeError, ValueError, IndexError, np.linalg.LinAlgError) as exc:
                left_out.add(c.full_name(c.IDENTIFICATION_REPORT, config.get("namespace", "/")),
                             f"identification of episode {episode.index} unusable", f"e.g. {_one_line(exc)}")
            continue
        record = _record(episode, stamps, streams, platform, every_sample)
        if record is None:
            continue
        ptp = record.posture_desired.max(axis=0) - record.posture_desired.min(axis=0)
        records[episode.controller] = record
        if record.time[-1] - record.time[0] >= WINDOW:
            results[episode.controller] = analyse(record, ptp, platform, keep_record=10)
    if not records:
        error = BagError(f"bag {path}: no complete tracking episode"
                         + (" in what is left" if left_out else ""))
        error.left_out = left_out.lines()
        raise error
    if not results:
        raise ShortRun(f"bag {path}: every tracking episode is shorter than Eq. (52)'s {WINDOW:g} s "
                       f"window", records, left_out.lines())
    tracking = [e for e in episodes if e.phase == "tracking"][0]
    result = ExperimentResult(scenario, tracking.load, float(platform.load(tracking.load).mass),
                              tracking.seed, results, identification, ptp)
    cueing = _cueing(options, settings, records, episodes, streams, left_out) if options.cueing else {}
    stats = {"messages": data["messages"], "complete": not missing, "missing": missing, "idle": data["idle"],
             "left_out": left_out.lines(), "damage_notes": left_out.notes,
             "episodes": [json.loads(e.to_json()) for e in episodes],
             "real_time_factor": real_time_factor}
    result.records, result.cueing = records, cueing
    stats["cueing"] = {name: {"cued": report["cued"], "reached": report["reached"]}
                       for name, report in result.cueing.items()}
    return result, stats


def _cueing(options, settings, records: dict, episodes, streams: dict, left_out) -> dict:
    """Per controller, the cueing figures (rps3.cueing_quality) of the telemetry the run was cued
    from: the cued reference's, and the posture the platform reached (its ground truth) against the
    same vehicle; with the telemetry run, for the figures. A file: its telemetry cued again as the
    nodes cued it (a file no longer there is left out). Live telemetry: the samples the cueing took
    (vehicle_motion), each held from the sample it first shaped, against the reference it cued
    (desired). Samples the bag lacks (real time) are interpolated on the 1 kHz grid."""
    from rps3_msgs_py import contract as c
    from ..config.cueing import load_cueing_config
    from ..cueing_input import TelemetryError, load_telemetry, run_telemetry
    from ..cueing_quality import cueing_quality, perceived_channels
    from ..kinematics import PlatformGeometry
    cfg = load_cueing_config()
    live = options.cueing.startswith("udp:")        # rps3_graph.run.live_cueing
    if not live:
        try:
            telemetry, _ = load_telemetry(options.cueing, cfg.gravity)
        except (TelemetryError, OSError) as exc:
            left_out.add("cueing", "the telemetry file is not readable here: no cueing figures", _one_line(exc), None)
            return {}
    platform = settings.platform
    geom = PlatformGeometry.from_config(platform.geometry, platform.cylinder)
    dt = platform.simulation.control_period
    out = {}
    for name, record in records.items():
        n = int(round(record.time[-1] / dt)) + 1
        posture = _on_grid(record.time / dt, record.posture, n)
        if live:
            episode = next(e for e in episodes if e.phase == "tracking" and e.controller == name)
            run = _live_run(episode, streams[c.VEHICLE_MOTION.name], streams[c.DESIRED.name], n, dt, cfg.gravity)
            if run is None:
                left_out.add(c.VEHICLE_MOTION.name, f"none in the {name} episode: no cueing figures for it", "", None)
                continue
        else:
            run = run_telemetry(telemetry, cfg, dt, duration=(n - 1) * dt)
        out[name] = {"cued": cueing_quality(geom, cfg, dt, run.specific_force, run.angular_rate, run.series),
                     "reached": perceived_channels(geom, cfg, dt, run.specific_force, run.angular_rate,
                                                   posture, np.gradient(posture, dt, axis=0)),
                     "run": run, "posture": posture, "geom": geom, "cfg": cfg, "dt": dt}
    return out


def _on_grid(index, values, n: int) -> np.ndarray:
    """(N, m) values at sample indices ``index`` (increasing) interpolated on samples 0..n-1."""
    grid = np.arange(n)
    return np.column_stack([np.interp(grid, index, values[:, j]) for j in range(values.shape[1])])


def _live_run(episode, vehicle: dict, desired: dict, n: int, dt: float, gravity: float):
    """A TelemetryRun of live telemetry from the bag: the vehicle's specific force and rate, each
    sample held from the sample it first shaped (at rest before the first), and the cued series
    from the desired stream (without the tilt channel, which is not on the wire). None without a
    vehicle sample in the episode."""
    from ..cueing import CueingSeries
    from ..cueing_input import TelemetryRun
    taken = sorted((episode.index_of(s), v) for s, v in vehicle.items() if episode.index_of(s) is not None)
    taken = [(k, v) for k, v in taken if k < n]
    if not taken:
        return None
    force = np.tile([0.0, 0.0, gravity], (n, 1))
    rate = np.zeros((n, 3))
    for (k, (f, w)), nxt in zip(taken, [k for k, _ in taken[1:]] + [n]):
        force[k:nxt], rate[k:nxt] = f, w
    have = sorted((episode.index_of(s), d) for s, d in desired.items() if episode.index_of(s) is not None)
    index = np.array([k for k, _ in have], float)
    series = {f: _on_grid(index, np.array([d[f] for _, d in have]), n)
              for f in ("posture", "posture_dot", "posture_ddot", "posture_dddot")}
    return TelemetryRun(CueingSeries(time=np.arange(n) * dt, demand=None, tilt=None, tilt_rate=None, **series),
                        force, rate, {})


class ShortRun(BagError):
    """The bag is fine but too short for the tables; ``records`` holds what it contains."""

    def __init__(self, message: str, records: dict, left_out: list | None = None):
        super().__init__(message)
        self.records = records
        self.left_out = left_out or []


def _record(episode, stamps, streams, platform, every_sample: bool = True):
    """The TrackingRecord of one episode; None when it is incomplete: ``every_sample`` (a whole
    lockstep bag) any sample missing, else fewer than 10 % of them there."""
    from rps3_msgs_py import contract as c
    from ..experiment import TrackingRecord
    needed = [streams[t.name] for t in (c.DESIRED, c.GROUND_TRUTH, c.JOINT_STATES, c.PRESSURES, c.VALVE_VOLTAGES)]
    present = [s for s in stamps if all(s in stream for stream in needed)]
    if len(present) < (len(stamps) if every_sample else 0.1 * len(stamps)):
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
    theta = theta_b = load = None
    if episode.controller in ("ARC", "ARCPI"):
        est = [streams[c.ESTIMATES.name].get(s) for s in stamps]
        if all(e is not None for e in est) or not every_sample:
            lost = (np.full((3, 3), np.nan), np.full(3, np.nan), np.full(len(c.LOAD_NAMES), np.nan))
            est = [e if e is not None else lost for e in est]
            theta = np.array([e[0] for e in est])
            theta_b = np.array([e[1] for e in est])
            load = np.array([e[2] for e in est])
    return TrackingRecord(
        episode.controller, time, np.array([d["posture"] for d in desired]),
        np.array([t["posture"] for t in truth]), np.array([d["position"] for d in desired]), rods,
        voltage, np.array([t["pressure_a"] - k_area * t["pressure_b"] for t in truth]),
        np.array([p[0] for p in pressures]), np.array([p[1] for p in pressures]), theta, theta_b,
        load)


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
