"""Bag tools on damaged and tampered bags (issue 13), without ROS: ``rps3 bag info`` verifies the
file itself, ``rps3 bag repair`` salvages every intact chunk and keeps the original, and
``rps3 analyze`` leaves out a damaged chunk's, a second writer's and malformed messages, naming
them, and computes the tables from the rest.

Every bag is written by rps3.bag.BagWriter (the recorder's writer); what the tools must find is
counted independently here with mcap's own reader on the intact file.
"""
import functools
import json
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from rps3.bag import BagWriter, qos_profile_dict
from rps3.bag_repair import check_bag, repair_bag
from rps3_msgs_py import contract as c

ROOT = Path(__file__).resolve().parents[1]
T0 = 1_700_000_000_000_000_000             # log time of sample 0 (receive time, ns since the epoch)
START = 1_000_000_000                      # the episode's t_0 (sim time)
SAMPLES = 10_600                           # 10.6 s at 1 kHz: Eq. (52)'s 10 s window fits
EPOCH = "epoch:7"
STREAMS = ("joint_states", "pressures", "desired", "valve_voltages", "ground_truth")


@functools.lru_cache(maxsize=1)
def _store():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _header(stamp, frame_id=""):
    store = _store()
    return store.types["std_msgs/msg/Header"](
        stamp=store.types["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9),
        frame_id=frame_id)


def _state(stamp, names, position=(), effort=(), frame_id=""):
    store = _store()
    msg = store.types["sensor_msgs/msg/JointState"](
        header=_header(stamp, frame_id), name=list(names), position=np.asarray(position, float),
        velocity=np.array([], float), effort=np.asarray(effort, float))
    return bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def valve_command(stamp, u, frame_id=EPOCH):
    return _state(stamp, c.VALVE_NAMES, effort=u, frame_id=frame_id)


def _desired(stamp, k, posture, rods):
    store = _store()
    Duration = store.types["builtin_interfaces/msg/Duration"]
    point = store.types["trajectory_msgs/msg/JointTrajectoryPoint"](
        positions=np.concatenate([rods, posture]), velocities=np.zeros(6), accelerations=np.zeros(6),
        effort=np.zeros(6), time_from_start=Duration(sec=k // 1000, nanosec=(k % 1000) * 10**6))
    msg = store.types["trajectory_msgs/msg/JointTrajectory"](
        header=_header(stamp), joint_names=list(c.DESIRED_NAMES), points=[point])
    return bytes(store.serialize_cdr(msg, "trajectory_msgs/msg/JointTrajectory"))


def _sample(k):
    """The five 1 kHz messages of sample k: a slow sine to track, tracked with a known error."""
    stamp = START + k * c.CONTROL_PERIOD_NS
    t = k * 1e-3
    posture = np.array([0.05 * math.sin(2 * t), 0.04 * math.sin(3 * t), 0.02 * math.sin(t)])
    error = np.array([1e-4, -2e-4, 5e-5]) * math.sin(7 * t)
    rods = np.full(3, 0.3) + 0.01 * math.sin(t)
    truth = np.zeros(len(c.GROUND_TRUTH_NAMES))
    truth[0:3] = posture + error
    names = list(c.GROUND_TRUTH_NAMES)
    truth[names.index("pressure_a_1"):names.index("pressure_a_1") + 3] = 3e5
    truth[names.index("pressure_b_1"):names.index("pressure_b_1") + 3] = 2e5
    truth[names.index("supply_pressure")] = 7e5
    return {"joint_states": _state(stamp, c.ROD_NAMES, position=rods),
            "pressures": _state(stamp, c.PRESSURE_NAMES, effort=[3e5] * 3 + [2e5] * 3 + [7e5]),
            "desired": _desired(stamp, k, posture, rods),
            "valve_voltages": valve_command(stamp, [5.0 + math.sin(t), 5.0, 4.9]),
            "ground_truth": _state(stamp, c.GROUND_TRUTH_NAMES, position=truth)}


EPISODE = c.Episode(index=0, phase="tracking", controller="PID", load="none", seed=1, samples=SAMPLES,
                    start_ns=START, final=True)


def write_run(path, inject=None, chunk_size=64 * 1024, samples=SAMPLES, omit=()):
    """An rps3 run's bag as the recorder writes it (one PID tracking episode, lockstep); ``inject``
    (k, write, writer) may add messages after sample k's, ``write(topic, raw)``; ``samples`` fewer than
    the episode's cut it short (what a small bag for many checks needs); ``omit`` holds the
    (k, stream) whose message the recording lacks (real time loses samples)."""
    writer = BagWriter(path, chunk_size=chunk_size)
    qos = [qos_profile_dict("reliable", "transient_local", 5000)]
    for name in STREAMS:
        topic = next(t for t in (c.JOINT_STATES, c.PRESSURES, c.DESIRED, c.VALVE_VOLTAGES, c.GROUND_TRUTH)
                     if t.name == name)
        writer.add_topic(f"/{name}", topic.type, qos)
    writer.custom_data["rps3_run"] = {
        "options": {"scenario": "compound", "clock_mode": "lockstep", "duration": SAMPLES / 1000 - 0.001,
                    "identification_duration": 0.0},
        "controllers": ["PID"], "episodes": [json.loads(EPISODE.to_json())], "namespace": "/"}
    writer.record_custom_data()
    for k in range(samples):
        log_time = T0 + k * 1_000_000
        for name, raw in _sample(k).items():
            if (k, name) not in omit:
                writer.write(f"/{name}", log_time, raw)
        if inject is not None:
            inject(k, lambda topic, raw, t=log_time: writer.write(topic, t + 500_000, raw), writer)
    writer.close()
    return path


@pytest.fixture(scope="module")
def clean_run(tmp_path_factory):
    return write_run(tmp_path_factory.mktemp("clean") / "run")


def copy_bag(bag, target):
    shutil.copytree(bag, target)
    return target


def mcap_file(bag):
    (file,) = bag.glob("*.mcap")
    return file


def chunk_contents(file):
    """[(chunk start, end, {topic: [log times]})] of every chunk, read with mcap's own reader."""
    from mcap.reader import make_reader
    from mcap.records import Channel, Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk
    with open(file, "rb") as f:
        indexes = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda i: i.chunk_start_offset)
    out, topics = [], {}
    with open(file, "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    for index, chunk in zip(indexes, chunks):
        held = {}
        for item in breakup_chunk(chunk):
            if isinstance(item, Channel):
                topics[item.id] = item.topic
            elif isinstance(item, Message):
                held.setdefault(topics[item.channel_id], []).append(item.log_time)
        out.append((index.chunk_start_offset, index.chunk_start_offset + index.chunk_length, held))
    return out


def mcap_counts(file):
    """Messages per topic, as mcap's reader counts them (file intact)."""
    from mcap.reader import make_reader
    counts = {}
    with open(file, "rb") as f:
        for _, channel, _ in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def flip_bit(file, offset, bit=3):
    data = bytearray(file.read_bytes())
    data[offset] ^= 1 << bit
    file.write_bytes(bytes(data))


def rps3(*args):
    done = subprocess.run([str(ROOT / "rps3"), *map(str, args)], capture_output=True, text=True, timeout=600)
    return done.returncode, done.stdout, done.stderr


def said(err, command):
    """The lines a command printed on stderr under its own name (not the launcher's start-up notes)."""
    return [line for line in err.splitlines() if line.startswith(f"rps3 {command}")]


# ---- bag info --------------------------------------------------------------------------------------

def test_info_verifies_an_intact_bag_and_counts_from_the_file(clean_run):
    check = check_bag(clean_run)
    assert not check.damaged, check.lines()
    assert check.counts == mcap_counts(mcap_file(clean_run)) == {f"/{n}": SAMPLES for n in STREAMS}
    assert all(chunk.readable for chunk in check.scans[0].chunks) and len(check.scans[0].chunks) > 50
    code, out, err = rps3("bag", "info", clean_run)
    assert code == 0, err
    assert "verified:  intact" in out and "/valve_voltages" in out and str(SAMPLES) in out


def test_one_flipped_bit_names_the_chunk_its_offset_topics_counts_and_time_range(clean_run, tmp_path):
    bag = copy_bag(clean_run, tmp_path / "run")
    file = mcap_file(bag)
    chunks = chunk_contents(file)
    start, end, held = chunks[len(chunks) // 2]
    flip_bit(file, (start + end) // 2)
    check = check_bag(bag)
    assert check.damaged
    damage = check.scans[0].damage
    assert [d.offset for d in damage] == [start], [d.describe() for d in damage]
    assert damage[0].lost == {topic: len(times) for topic, times in held.items()}
    assert (damage[0].first_ns, damage[0].last_ns) == (min(min(t) for t in held.values()),
                                                        max(max(t) for t in held.values()))
    expected = {f"/{n}": SAMPLES - len(held.get(f"/{n}", [])) for n in STREAMS}
    assert check.counts == expected
    code, out, err = rps3("bag", "info", bag)
    assert code == 1, (out, err)
    line = next(x for x in out.splitlines() if x.startswith("DAMAGED:") and f"byte {start}" in x)
    assert "corrupt Chunk" in line and "into the bag" in line
    for topic, times in held.items():
        assert f"{len(times)} on {topic}" in line
    # metadata.yaml still says every sample is there: the damage line accounts for the difference
    assert not [x for x in out.splitlines() if "(metadata.yaml) unreadable" in x]


def test_truncated_file_and_missing_metadata_are_damage(clean_run, tmp_path):
    bag = copy_bag(clean_run, tmp_path / "run")
    file = mcap_file(bag)
    chunks = chunk_contents(file)
    cut = (chunks[-5][0] + chunks[-5][1]) // 2
    kept = {}
    for start, end, held in chunks:
        if end <= cut:
            for topic, times in held.items():
                kept[topic] = kept.get(topic, 0) + len(times)
    with open(file, "r+b") as f:
        f.truncate(cut)
    lines = check_bag(bag).lines()              # metadata.yaml says what the cut took, per topic
    for name in STREAMS:
        assert f"/{name}: {SAMPLES - kept[f'/{name}']} of {SAMPLES} messages (metadata.yaml) unreadable" in lines
    (bag / "metadata.yaml").unlink()
    check = check_bag(bag)
    assert check.counts == kept
    fatal = [d for d in check.scans[0].damage if d.fatal]
    assert [d.offset for d in fatal] == [chunks[-5][0]] and "cut short" in fatal[0].reason
    assert any("metadata.yaml missing" in p for p in check.problems)
    code, out, _ = rps3("bag", "info", bag)
    assert code == 1 and "summary and footer MISSING" in out and f"byte {chunks[-5][0]}" in out


def test_metadata_disagreeing_with_the_file_is_named(clean_run, tmp_path):
    bag = copy_bag(clean_run, tmp_path / "run")
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"]["topics_with_message_count"][0]["message_count"] = 123
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    check = check_bag(bag)
    assert not check.files_damaged
    assert check.problems == [f"metadata.yaml says 123 messages on /joint_states, the files hold {SAMPLES}"]


def test_a_flipped_bit_outside_the_chunks_fails_the_data_section_or_summary_crc(clean_run, tmp_path):
    from mcap.reader import make_reader
    bag = copy_bag(clean_run, tmp_path / "run")
    file = mcap_file(bag)
    with open(file, "rb") as f:
        summary = make_reader(f).get_summary()
    metadata_at = next(i.offset for i in summary.metadata_indexes)
    length = int.from_bytes(file.read_bytes()[metadata_at + 1:metadata_at + 9], "little")
    flip_bit(file, metadata_at + 9 + length - 3, bit=0)         # a character of the rps3 record's last value
    scan = check_bag(bag).scans[0]
    assert any("data section CRC mismatch" in d.reason for d in scan.damage), [d.reason for d in scan.damage]
    assert scan.counts == {f"/{n}": SAMPLES for n in STREAMS}   # no message lost
    bag2 = copy_bag(clean_run, tmp_path / "run2")
    size = mcap_file(bag2).stat().st_size
    flip_bit(mcap_file(bag2), size - 60)                         # in the summary section
    scan = check_bag(bag2).scans[0]
    assert any("summary section CRC mismatch" in d.reason for d in scan.damage)
    assert scan.counts == {f"/{n}": SAMPLES for n in STREAMS}


def test_any_one_flipped_bit_is_found_and_costs_at_most_one_chunk(tmp_path):
    """Bits flipped one at a time across a whole small bag (header, chunks, message indexes,
    metadata, summary, footer, magic): every flip is reported, what is unreadable is what the
    damage lines name (counted from the file's index), never more than one chunk's messages, and
    the repair keeps the original and holds exactly what the check counted (mcap's reader)."""
    import random
    clean = write_run(tmp_path / "clean" / "run", chunk_size=4096, samples=300)
    file = mcap_file(clean)
    data = file.read_bytes()
    total = mcap_counts(file)
    biggest_chunk = max(sum(len(t) for t in held.values()) for _, _, held in chunk_contents(file))
    rng = random.Random(13)
    positions = sorted(set(rng.sample(range(len(data)), 60)) | {0, 9, len(data) - 1, len(data) - 30,
                                                                   len(data) - 200})
    for i, position in enumerate(positions):
        bag = copy_bag(clean, tmp_path / f"flip{i}" / "run")
        flip_bit(mcap_file(bag), position, bit=i % 8)
        check = check_bag(bag)
        where = f"bit {i % 8} of byte {position} of {len(data)}"
        assert check.files_damaged, where
        scan = check.scans[0]
        if position < 8:
            assert scan.damage[0].reason.startswith("not an MCAP file"), where
            continue
        missing = {t: n - scan.counts.get(t, 0) for t, n in total.items() if n != scan.counts.get(t, 0)}
        assert sum(missing.values()) <= biggest_chunk, (where, missing)
        assert scan.lost == missing, (where, [d.describe() for d in scan.damage])
        damaged = mcap_file(bag).read_bytes()
        report = repair_bag(bag)
        assert report.original_file.read_bytes() == damaged, where
        assert mcap_counts(mcap_file(bag)) == {t: n for t, n in scan.counts.items() if n}, where
        assert not check_bag(bag).damaged, where


def test_a_dead_writers_bag_decodes_every_channel_when_its_first_chunk_is_corrupt(tmp_path):
    """No summary (the writer died) and the chunk holding every Schema and Channel record is
    corrupt: the writer's top-level copy of each definition (rps3.bag.CHANNEL_METADATA) still
    decodes every other chunk."""
    bag = write_run(tmp_path / "run", chunk_size=4096, samples=300)
    file = mcap_file(bag)
    chunks = chunk_contents(file)
    file.write_bytes(file.read_bytes()[:chunks[-1][1]])          # cut after the last chunk
    (bag / "metadata.yaml").unlink()
    first_start, first_end, first_held = chunks[0]
    flip_bit(file, (first_start + first_end) // 2)
    check = check_bag(bag)
    expected = {f"/{n}": 300 - len(first_held.get(f"/{n}", [])) for n in STREAMS}
    assert check.counts == expected
    assert check.scans[0].damage[0].offset == first_start
    report = repair_bag(bag)
    assert mcap_counts(mcap_file(bag)) == expected == report.messages


# ---- repair -----------------------------------------------------------------------------------------

def test_repair_salvages_every_chunk_around_a_corrupt_one_and_keeps_the_original(clean_run, tmp_path):
    bag = copy_bag(clean_run, tmp_path / "run")
    file = mcap_file(bag)
    chunks = chunk_contents(file)
    start, end, held = chunks[7]
    flip_bit(file, start + 200)
    damaged_bytes = file.read_bytes()
    code, out, err = rps3("bag", "repair", bag)
    assert code == 0, err
    original = file.with_name(file.name + ".orig")
    assert original.read_bytes() == damaged_bytes                   # kept as it was
    assert (bag / "metadata.yaml.orig").exists()
    lost = {topic: len(times) for topic, times in held.items()}
    expected = {f"/{n}": SAMPLES - lost.get(f"/{n}", 0) for n in STREAMS}
    assert mcap_counts(file) == expected                            # mcap's reader, on the repaired file
    for topic, n in lost.items():
        assert f"{topic}: {expected[topic]} ({n} lost in damaged chunks)" in out
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]} == expected
    assert not check_bag(bag).damaged
    # a second repair finds nothing to do; one that would overwrite the kept original is refused
    assert rps3("bag", "repair", bag)[1].strip().endswith("nothing to repair")
    flip_bit(file, chunk_contents(file)[0][0] + 300)
    before = original.read_bytes()
    code, _, err = rps3("bag", "repair", bag)
    assert code == 1 and "Traceback" not in err
    (line,) = said(err, "bag repair")
    assert "refused" in line and "run_0.mcap.orig" in line
    assert original.read_bytes() == before


def test_repair_without_metadata_rebuilds_it_and_leaves_an_intact_file_untouched(clean_run, tmp_path):
    bag = copy_bag(clean_run, tmp_path / "run")
    file = mcap_file(bag)
    original = file.read_bytes()
    (bag / "metadata.yaml").unlink()
    report = repair_bag(bag)
    assert file.read_bytes() == original and report.original_file is None
    assert not file.with_name(file.name + ".orig").exists()
    assert report.actions == ["wrote metadata.yaml (there was none)"]
    rebuilt = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    reference = yaml.safe_load((clean_run / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert rebuilt["topics_with_message_count"] == reference["topics_with_message_count"]
    assert json.loads(rebuilt["custom_data"]["rps3_run"]) == json.loads(reference["custom_data"]["rps3_run"])
    assert not check_bag(bag).damaged


# ---- analyze ----------------------------------------------------------------------------------------

def _analyze(bag):
    from rps3.commands.analyze import analyze_bag
    return analyze_bag(bag)


@pytest.fixture(scope="module")
def clean_tables(clean_run):
    result, stats = _analyze(clean_run)
    assert stats["left_out"] == [] and stats["complete"]
    return result


def _e_rms(result):
    return {axis: value for axis, value in result.controllers["PID"].errors.items()}


def test_analyze_leaves_out_a_second_writer_and_nan_messages_naming_each(clean_run, clean_tables, tmp_path):
    """A second writer on valve_voltages: other commands for existing samples and for samples the
    recording lacks (another epoch, higher or lower: the controller's epochs never decrease), one
    for a sample with the genuine epoch (which then cannot be told apart: the sample goes), stamps
    off the 1 ms grid, stamps outside the episode; and NaN messages. Each kind is left out with one
    line naming topic, count and reason; the tables equal the clean bag's (the samples left out
    lie before Eq. (52)'s window)."""
    other_epoch, same_epoch, off_grid, outside, nans = [1000, 2000, 5000], [200], [300, 301], [SAMPLES + 10], [4000]
    gaps = {250: "epoch:999", 260: "epoch:3"}          # samples whose genuine command is not in the bag

    def inject(k, write, _):
        stamp = START + k * c.CONTROL_PERIOD_NS
        if k in other_epoch:
            write("/valve_voltages", valve_command(stamp, [10.0, 10.0, 10.0], frame_id="epoch:999"))
        if k in gaps:
            write("/valve_voltages", valve_command(stamp, [10.0, 10.0, 10.0], frame_id=gaps[k]))
        if k in same_epoch:
            write("/valve_voltages", valve_command(stamp, [0.0, 0.0, 0.0]))
        if k in off_grid:
            write("/valve_voltages", valve_command(stamp + 400_000, [0.0, 0.0, 0.0]))
        if k == SAMPLES - 1:
            for j in outside:
                write("/valve_voltages", valve_command(START + j * c.CONTROL_PERIOD_NS, [10.0, 0.0, 10.0]))
        if k in nans:
            write("/valve_voltages", valve_command(stamp, [float("nan"), 5.0, 5.0]))
            write("/ground_truth", _state(stamp, c.GROUND_TRUTH_NAMES,
                                          position=[float("nan")] * len(c.GROUND_TRUTH_NAMES)))
    bag = write_run(tmp_path / "tampered", inject, omit={(k, "valve_voltages") for k in gaps})
    result, stats = _analyze(bag)
    lines = stats["left_out"]
    expect = {("/valve_voltages", "epoch breaks the controller's non-decreasing epochs"): len(other_epoch) + len(gaps),
              ("/valve_voltages", "none of them told apart"): 2 * len(same_epoch),
              ("/valve_voltages", "off the 1 ms grid"): len(off_grid),
              ("/valve_voltages", "outside every episode"): len(outside),
              ("/valve_voltages", "malformed"): len(nans),
              ("/ground_truth", "malformed"): len(nans)}
    assert len(lines) == len(expect), lines
    for (topic, words), n in expect.items():
        matching = [x for x in lines if x.startswith(f"left out {topic}: {n} message{'s' if n > 1 else ''}, ")
                    and words in x]
        assert len(matching) == 1, (topic, words, n, lines)
    assert all("must be finite" in x for x in lines if "malformed" in x)
    record = result.records["PID"]
    assert len(record.time) == SAMPLES - len(same_epoch) - len(gaps)
    assert not np.isin(np.round(record.time * 1000).astype(int), same_epoch + list(gaps)).any()
    assert _e_rms(result) == _e_rms(clean_tables)
    code, out, err = rps3("analyze", bag, "--no-figures", "--out", tmp_path / "out")
    assert code == 0 and "Traceback" not in err, err
    printed = [x for x in out.splitlines() if x.startswith("rps3 analyze: left out")]
    assert printed == [f"rps3 analyze: {x}" for x in lines] and "tables computed from what is left" in out


def test_analyze_leaves_out_messages_of_another_type_garbage_and_bad_documents(tmp_path):
    """Messages on the run's topics that are of another type, undecodable CDR or documents that are
    no JSON object: each kind left out in one line, no traceback, the tables still computed."""
    store = _store()
    string = lambda text: bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](data=text),
                                                    "std_msgs/msg/String"))
    foreign = {}

    def inject(k, write, writer):
        if k == 0:              # a channel of another type on the same topic (mcap's writer under BagWriter)
            schema = writer._writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
            foreign["channel"] = writer._writer.register_channel("/valve_voltages", "cdr", schema)
            writer.add_topic("/identification_report", "std_msgs/msg/String",
                             [qos_profile_dict("reliable", "transient_local", 1)])
        if k in (10, 20):
            writer._writer.add_message(foreign["channel"], log_time=T0 + k * 10**6, publish_time=T0 + k * 10**6,
                                       data=string("10.0 10.0 10.0"), sequence=0)
        if k == 30:
            write("/joint_states", b"\x00\x01\x00\x00\xff\xff")
        if k == 40:
            write("/identification_report", string("not json {"))
            write("/identification_report", string("[1, 2]"))

    path = write_run(tmp_path / "run", inject)
    result, stats = _analyze(path)
    lines = stats["left_out"]
    assert len(lines) == 3, lines
    assert "left out /valve_voltages: 2 messages, of type std_msgs/msg/String, not the contract's " \
           "sensor_msgs/msg/JointState" in lines
    assert any(x.startswith("left out /joint_states: 1 message, undecodable as sensor_msgs/msg/JointState")
               for x in lines)
    assert any(x.startswith("left out /identification_report: 2 messages, not a JSON object") for x in lines)
    assert len(result.records["PID"].time) == SAMPLES


def test_analyze_a_bag_with_a_corrupt_chunk_uses_every_other_chunk(clean_run, clean_tables, tmp_path):
    bag = copy_bag(clean_run, tmp_path / "run")
    (bag / "metadata.yaml").unlink()                   # the run configuration is in the file too
    file = mcap_file(bag)
    chunks = chunk_contents(file)
    start, end, held = chunks[len(chunks) // 2]
    flip_bit(file, (start + end) // 2)
    result, stats = _analyze(bag)
    for topic, times in held.items():
        line = next(x for x in stats["left_out"] if x.startswith(f"left out {topic}:"))
        assert line.startswith(f"left out {topic}: {len(times)} messages, unreadable: corrupt Chunk"), line
        assert f"at byte {start}" in line
    lost_stamps = len(held["/ground_truth"])          # log time k <-> sample k in this bag
    assert len(result.records["PID"].time) == SAMPLES - len(
        {t for times in held.values() for t in times})
    assert lost_stamps > 0 and _e_rms(result) != _e_rms(clean_tables)
    code, out, err = rps3("analyze", bag, "--no-figures", "--out", tmp_path / "out")
    assert code == 0 and "Traceback" not in err, err
    assert "tables computed from what is left" in out


def test_analyze_refuses_bad_input_in_one_line(tmp_path, clean_run):
    code, _, err = rps3("analyze", tmp_path / "nothing")
    assert code == 2 and "Traceback" not in err
    assert said(err, "analyze") == [f"rps3 analyze: bag {tmp_path / 'nothing'}: no such file or directory"]
    for verb in ("info", "repair"):
        code, _, err = rps3("bag", verb, tmp_path / "nothing")
        assert code in (1, 2) and "Traceback" not in err
        assert len(said(err, "bag")) == 1 and "no such file or directory" in err
    bag = copy_bag(clean_run, tmp_path / "run")
    meta_file = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_file.read_text())
    config = json.loads(meta["rosbag2_bagfile_information"]["custom_data"]["rps3_run"])
    config["episodes"][0]["samples"] = 1
    meta["rosbag2_bagfile_information"]["custom_data"]["rps3_run"] = json.dumps(config)
    meta_file.write_text(yaml.safe_dump(meta, sort_keys=False))
    # the file's own rps3 record wins over an edited metadata.yaml
    from rps3.bag_repair import bag_custom_data
    assert bag_custom_data(bag)["rps3_run"]["episodes"][0]["samples"] == SAMPLES
    # a run configuration with an episode of 1 sample: refused naming the field and its limit
    write = BagWriter(tmp_path / "bad", chunk_size=4096)
    write.custom_data["rps3_run"] = config
    write.close()
    code, _, err = rps3("analyze", tmp_path / "bad")
    assert code == 2 and "Traceback" not in err
    assert said(err, "analyze") == [
        f"rps3 analyze: bag {tmp_path / 'bad'}: run configuration rps3_run.episodes: episode.samples = 1: must be >= 2"]
