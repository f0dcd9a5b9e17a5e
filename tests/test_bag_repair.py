"""Recording that survives: a bag whose writer died is read to its last complete record, repaired,
and opened by both mcap and rosbags; a corrupt range gives a clear error plus the readable part."""
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import yaml

from rps3.bag import BagError, message_definition, qos_profile_dict, read_messages, type_hash
from rps3.bag_repair import BagDamaged, check_writable, read_tolerant, repair_bag, scan_mcap

JOINT_STATE = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"
N = 1500                                   # samples at 1 kHz on /joint_states, every 10th on /note
T0 = 1_700_000_000_000_000_000


def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _joint_state(store, k):
    JointState = store.types[JOINT_STATE]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    msg = JointState(header=Header(stamp=Time(sec=k // 1000, nanosec=(k % 1000) * 1_000_000), frame_id=""),
                     name=["rod_1", "rod_2", "rod_3"], position=np.array([k * 1e-6, -k * 1e-6, 0.5]),
                     velocity=np.array([], float), effort=np.array([], float))
    return store.serialize_cdr(msg, JOINT_STATE)


def write_bag(directory, chunk_size=4096):
    """A rosbag2-layout MCAP written with mcap's Writer (zstd chunks of ``chunk_size``), no
    metadata.yaml: what a recorder leaves when it dies before closing."""
    from mcap.writer import CompressionType, Writer
    store = _typestore()
    directory.mkdir()
    file = directory / f"{directory.name}_0.mcap"
    qos = yaml.safe_dump([qos_profile_dict("reliable", "volatile", 100)], sort_keys=False).strip()
    with open(file, "wb") as stream:
        writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="test")
        channels = {}
        for topic, type_name in (("/joint_states", JOINT_STATE), ("/note", STRING)):
            schema = writer.register_schema(type_name, "ros2msg", message_definition(type_name).encode())
            channels[topic] = writer.register_channel(topic, "cdr", schema, {
                "offered_qos_profiles": qos, "topic_type_hash": type_hash(type_name)})
        writer.add_metadata("rps3", {"scenario": '"compound"'})
        for k in range(N):
            t = T0 + k * 1_000_000
            writer.add_message(channels["/joint_states"], log_time=t, publish_time=t,
                               data=_joint_state(store, k), sequence=k)
            if k % 10 == 0:
                note = store.serialize_cdr(store.types[STRING](data=f"sample {k}"), STRING)
                writer.add_message(channels["/note"], log_time=t, publish_time=t, data=note, sequence=k)
        writer.finish()
    return file


def chunks_of(file):
    """(start offset, end offset, message start time, end time) of every chunk, from the summary."""
    from mcap.reader import make_reader
    with open(file, "rb") as f:
        summary = make_reader(f).get_summary()
    return [(c.chunk_start_offset, c.chunk_start_offset + c.chunk_length, c.message_start_time,
             c.message_end_time) for c in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)]


def messages_in_chunks(file, keep):
    """Log times (per topic) of the messages inside the chunks ``keep(start, end)`` selects, read
    chunk by chunk with mcap's own StreamReader (the i-th Chunk record is the i-th chunk index)."""
    from mcap.records import Channel, Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk
    spans = chunks_of(file)
    out = {"/joint_states": [], "/note": []}
    topics, index = {}, 0
    with open(file, "rb") as f:
        for record in StreamReader(f, emit_chunks=True).records:
            if not isinstance(record, Chunk):
                continue
            start, end = spans[index][:2]
            index += 1
            for item in breakup_chunk(record):
                if isinstance(item, Channel):
                    topics[item.id] = item.topic
                elif isinstance(item, Message) and keep(start, end):
                    out[topics[item.channel_id]].append(item.log_time)
    return out


def read_with_rosbags(directory):
    from rosbags.highlevel import AnyReader
    out = {"/joint_states": [], "/note": []}
    last = None
    with AnyReader([directory], default_typestore=_typestore()) as reader:
        for connection, timestamp, raw in reader.messages():
            out[connection.topic].append(timestamp)
            if connection.topic == "/joint_states":
                last = reader.deserialize(raw, connection.msgtype)
    return out, last


def summary_of(file):
    from mcap.reader import make_reader
    with open(file, "rb") as f:
        return make_reader(f).get_summary()


def footer_offset(file):
    """Where the Footer record starts (opcode 1 + length 8 + 20 bytes, then the 8 magic bytes)."""
    return file.stat().st_size - 8 - 29


@pytest.mark.parametrize("where", ["mid_chunk", "mid_record_header", "before_footer"])
def test_truncated_bag_is_repaired_to_its_last_complete_chunk(tmp_path, where):
    bag = tmp_path / "run"
    file = write_bag(bag)
    chunks = chunks_of(file)
    assert len(chunks) > 20                                     # small chunks: many of them
    third = chunks[len(chunks) // 3]
    cut = {"mid_chunk": (third[0] + third[1]) // 2,
           "mid_record_header": third[0] + 4,
           "before_footer": footer_offset(file)}[where]
    if where == "before_footer":
        assert file.read_bytes()[cut] == 0x02                   # the Footer's opcode
    expected = messages_in_chunks(file, lambda start, end: end <= cut)
    with open(file, "r+b") as f:
        f.truncate(cut)

    report = repair_bag(bag)
    assert report.messages == {topic: len(times) for topic, times in expected.items()}
    assert report.last_timestamp_ns == max(expected["/joint_states"] + expected["/note"])
    assert report.original_file == file.with_name(file.name + ".orig") and report.original_file.exists()
    assert report.original_file.stat().st_size == cut                # the original, as it was
    # what is lost is the cut chunk's bytes (every record before it, message indexes included, is whole)
    assert report.bytes_lost == (0 if where == "before_footer" else cut - third[0])

    summary = summary_of(report.repaired_file)                  # a proper index and summary
    assert summary is not None and summary.statistics.message_count == report.total_messages
    rosbags_times, last = read_with_rosbags(bag)
    assert rosbags_times == expected
    k = (last.header.stamp.sec * 1000 + last.header.stamp.nanosec // 1_000_000)
    assert list(last.name) == ["rod_1", "rod_2", "rod_3"]
    assert last.position[0] == pytest.approx(k * 1e-6) and last.position[1] == pytest.approx(-k * 1e-6)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["message_count"] == report.total_messages
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert topics["/joint_states"]["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "reliable"
    assert topics["/joint_states"]["topic_metadata"]["type_description_hash"] == type_hash(JOINT_STATE)
    assert info["custom_data"] == {"scenario": '"compound"'}
    assert sum(1 for _ in read_messages(bag)) == report.total_messages   # what rps3 analyze reads


def test_tolerant_reader_yields_what_survives_a_corrupt_range_then_names_file_and_offset(tmp_path):
    bag = tmp_path / "run"
    file = write_bag(bag)
    chunks = chunks_of(file)
    start, end, lo, hi = chunks[5]
    expected = messages_in_chunks(file, lambda s, e: s != start)
    data = bytearray(file.read_bytes())
    middle = (start + end) // 2
    data[middle:middle + 32] = b"\xff" * 32                      # inside the compressed payload
    file.write_bytes(bytes(data))
    got = {"/joint_states": [], "/note": []}
    with pytest.raises(BagDamaged) as info:
        for topic, log_time, _, _, _ in read_tolerant(bag):
            got[topic].append(log_time)
    missing = {t: sorted(set(expected[t]) - set(got[t])) for t in got}
    extra = {t: sorted(set(got[t]) - set(expected[t])) for t in got}
    assert got == expected, (missing, extra, lo, hi)          # every other chunk, before and after
    error = info.value
    assert error.offset == start and str(file) in str(error) and f"byte offset {start}" in str(error)
    assert "corrupt Chunk" in error.reason


def test_a_corrupt_length_field_skips_to_the_next_chunk_the_summary_lists(tmp_path):
    """A chunk whose length field claims a terabyte: the file is whole (its summary checks out), so
    reading resumes at the next chunk its index lists; that chunk's messages, and only those, are
    lost and named from its message index. Without the summary, at the next chunk found whole."""
    bag = tmp_path / "run"
    file = write_bag(bag)
    chunks = chunks_of(file)
    start = chunks[8][0]
    expected = messages_in_chunks(file, lambda s, e: s != start)
    in_chunk = messages_in_chunks(file, lambda s, e: s == start)
    kept_without_summary = messages_in_chunks(file, lambda s, e: e <= chunks[12][0] and s != start)
    data = bytearray(file.read_bytes())
    data[start + 1:start + 9] = (1 << 40).to_bytes(8, "little")  # the chunk claims a terabyte
    file.write_bytes(bytes(data))
    scan = scan_mcap(file)
    assert scan.damage[0].offset == start and not scan.damage[0].fatal
    assert "declares 1099511627776 bytes" in scan.damage[0].reason
    assert scan.damage[0].length == chunks[9][0] - start
    assert scan.damage[0].lost == {t: len(v) for t, v in in_chunk.items() if v}
    assert sorted(m.log_time for m in scan.messages if scan.channels[m.channel_id].topic == "/joint_states") \
        == expected["/joint_states"]
    # without a summary (a writer that died) reading resumes at the first whole chunk that checks out
    truncated = tmp_path / "cut_0.mcap"
    truncated.write_bytes(bytes(data[:chunks[12][0]]))
    scan = scan_mcap(truncated)
    assert scan.damage[0].offset == start and not scan.damage[0].fatal
    assert scan.damage[0].length == chunks[9][0] - start
    assert scan.counts == {t: len(v) for t, v in kept_without_summary.items()}
    assert scan.damage[-1].fatal and "without its summary" in scan.damage[-1].reason


def test_an_intact_bag_reads_without_error_and_a_non_mcap_file_is_refused(tmp_path):
    bag = tmp_path / "run"
    write_bag(bag)
    assert sum(1 for _ in read_tolerant(bag)) == N + N // 10
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "junk_0.mcap").write_bytes(b"not a bag at all")
    with pytest.raises(BagDamaged, match=r"junk_0.mcap: not an MCAP file .* at byte offset 0"):
        list(read_tolerant(junk))
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match=r"empty: no \.mcap file"):
        repair_bag(tmp_path / "empty")


def test_recorder_killed_with_sigkill_loses_at_most_one_chunk(tmp_path):
    """rps3.bag.BagWriter in a child process that SIGKILLs itself mid-recording: the repaired bag
    holds every message up to the last chunk that reached the file."""
    bag = tmp_path / "killed"
    chunk = 8192
    script = textwrap.dedent(f"""
        import os, signal, sys
        from rps3.bag import BagWriter, qos_profile_dict
        from rosbags.typesys import Stores, get_typestore
        store = get_typestore(Stores.ROS2_JAZZY)
        String = store.types["{STRING}"]
        writer = BagWriter({str(bag)!r}, chunk_size={chunk})
        writer.add_topic("/note", "{STRING}", [qos_profile_dict("reliable", "volatile", 10)])
        for k in range(5000):
            writer.write("/note", {T0} + k * 1_000_000, store.serialize_cdr(String(data=f"sample {{k:06d}}"), "{STRING}"))
        sys.stdout.write("written\\n"); sys.stdout.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == -signal.SIGKILL and "written" in done.stdout, done.stderr
    assert not (bag / "metadata.yaml").exists()
    report = repair_bag(bag)
    message_bytes = 4 + 4 + len("sample 000000") + 1 + 3 + 9 + 22   # CDR + record framing, roughly
    lost = 5000 - report.messages["/note"]
    print(f"SIGKILL: {report.summary()}; lost {lost} of 5000")
    assert 0 < report.messages["/note"] < 5000
    assert lost * message_bytes <= chunk + 8192 * 2, lost       # the open chunk + the io buffer
    times, _ = read_with_rosbags_topic(bag, "/note")
    assert len(times) == report.messages["/note"] and times == sorted(times)


def read_with_rosbags_topic(directory, topic):
    from rosbags.highlevel import AnyReader
    times, last = [], None
    with AnyReader([directory], default_typestore=_typestore()) as reader:
        for connection, timestamp, raw in reader.messages():
            if connection.topic == topic:
                times.append(timestamp)
                last = raw
    return times, last


def test_unwritable_directory_and_full_disk_are_reported_at_start(tmp_path):
    assert check_writable(tmp_path / "new" / "bag", 1) > 0
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(BagError, match=r"bag directory .*file/bag: .*file is not a directory"):
        check_writable(blocker / "bag", 1)
    with pytest.raises(BagError, match=r"only [0-9.]+ MB free on its disk, the recording needs at least"):
        check_writable(tmp_path, 10 ** 18)
