"""The bag format: what the recorder writes opens in rosbags and mcap with the same content."""

import numpy as np
import pytest
import yaml

from rps3.bag import BagError, BagWriter, custom_data, message_definition, qos_profile_dict, read_messages, type_hash

serialization = pytest.importorskip("rclpy.serialization")
from rps3_msgs_py import cdr, contract as c, convert, ros  # noqa: E402


def _joint_state_payloads(n):
    """CDR as it travels on the wire (rosbags' serialiser: rclpy's serialize_message returns its
    buffer with spare capacity at the end, which DDS never sends and rosbags refuses)."""
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    JointState, Header, Time = (store.types[t] for t in ("sensor_msgs/msg/JointState", "std_msgs/msg/Header",
                                                          "builtin_interfaces/msg/Time"))
    out = []
    for k in range(n):
        sec, nsec = divmod(c.sample_stamp_ns(10**9, k), 10**9)
        msg = JointState(Header(Time(sec, nsec), ""), list(c.ROD_NAMES),
                         np.array([0.001 * k, -0.002 * k, 0.5]), np.empty(0), np.empty(0))
        out.append(bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState")))
    return out


@pytest.fixture
def bag(tmp_path):
    path = tmp_path / "run1"
    writer = BagWriter(path, chunk_size=4096)
    stream = c.qos_for(c.JOINT_STATES, "lockstep")
    writer.add_topic("/p1/joint_states", c.JOINT_STATES.type,
                     [qos_profile_dict(stream.reliability, stream.durability, stream.depth)])
    writer.add_topic("/p1/episode", c.EPISODE.type, [qos_profile_dict("reliable", "transient_local", 1)])
    for k, raw in enumerate(_joint_state_payloads(500)):
        writer.write("/p1/joint_states", 1_700_000_000_000_000_000 + k * 1_000_000, raw)
    writer.write("/p1/episode", 1_700_000_000_000_000_000, bytes.fromhex("00010000090000007b2261223a20317d00"))
    writer.custom_data["rps3_run"] = {"options": {"scenario": "compound"}, "episodes": []}
    writer.close()
    return path


def test_layout_and_metadata_version_9(bag):
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run1_0.mcap"]
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["message_count"] == 501
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert counts == {"/p1/joint_states": 500, "/p1/episode": 1}
    assert info["duration"]["nanoseconds"] == 499 * 1_000_000
    topic = info["topics_with_message_count"][0]["topic_metadata"]
    assert topic["type_description_hash"].startswith("RIHS01_")
    assert topic["offered_qos_profiles"][0]["reliability"] == "reliable"
    assert custom_data(bag)["rps3_run"]["options"]["scenario"] == "compound"


def test_rosbags_reads_back_every_sample_exactly(bag):
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:                  # refuses a bag whose QoS copies disagree
        assert {x.topic: x.msgcount for x in reader.connections} == {"/p1/joint_states": 500, "/p1/episode": 1}
    got = [(t, m) for t, _, m in read_messages(bag, {"/p1/joint_states"})]
    assert len(got) == 500
    for k, (_, msg) in enumerate(got):
        assert convert.stamp_ns(msg) == c.sample_stamp_ns(10**9, k)
        assert np.array_equal(convert.rod_positions(msg), [0.001 * k, -0.002 * k, 0.5])


def test_mcap_reader_sees_ros2msg_schemas_and_qos(bag):
    from mcap.reader import make_reader
    with open(bag / "run1_0.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
        schemas = {s.name: s for s in summary.schemas.values()}
        assert schemas["sensor_msgs/msg/JointState"].encoding == "ros2msg"
        channels = {ch.topic: ch for ch in summary.channels.values()}
        assert channels["/p1/joint_states"].message_encoding == "cdr"
        qos = yaml.safe_load(channels["/p1/joint_states"].metadata["offered_qos_profiles"])
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert qos == meta["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"]
        assert summary.statistics.message_count == 501
        assert len(summary.chunk_indexes) > 1            # small chunks: a dead writer loses little
        n = sum(1 for _ in reader.iter_messages(topics=["/p1/joint_states"]))
    assert n == 500


def test_schema_carries_each_dependency_once():
    text = message_definition("trajectory_msgs/msg/JointTrajectory")
    for dep in ("std_msgs/Header", "builtin_interfaces/Time", "trajectory_msgs/JointTrajectoryPoint",
                "builtin_interfaces/Duration"):
        assert text.count(f"MSG: {dep}\n") == 1, dep
    assert text.startswith("# The header is used")
    assert type_hash("sensor_msgs/msg/JointState") != type_hash("std_msgs/msg/String")
    with pytest.raises(BagError, match="no Nope.msg"):
        message_definition("std_msgs/msg/Nope")


def test_existing_or_missing_bags_are_refused_clearly(bag, tmp_path):
    with pytest.raises(BagError, match="already exists"):
        BagWriter(bag)
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="no metadata.yaml"):
        list(read_messages(tmp_path / "empty"))


def test_cdr_views_equal_rclpy_deserialisation():
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory
    from rps3.config.scenario import load_scenario
    from rps3.experiment import Settings, geometry_of
    from rps3.trajectory import build_joint_trajectory
    rng = np.random.default_rng(0)
    for names, fill in ((c.PRESSURE_NAMES, lambda m: ros.fill_pressures(m, 5 * 10**9 + 7, rng.random(3), rng.random(3), 1.0)),
                        (c.ESTIMATE_NAMES, lambda m: ros.fill_estimates(m, 10**9, rng.normal(size=(3, 3)), rng.random(3))),
                        (("x",), lambda m: m)):
        raw = serialization.serialize_message(fill(ros.named_state(names)))
        view, ref = cdr.JointStateView(raw), deserialize_message(raw, JointState)
        assert view.stamp == convert.stamp_ns(ref) == cdr.stamp_ns(raw)
        assert view.name == tuple(ref.name)
        for f in ("position", "velocity", "effort"):
            assert np.array_equal(getattr(view, f), np.asarray(getattr(ref, f)))
    settings = Settings.default()
    traj = build_joint_trajectory(geometry_of(settings.platform), load_scenario("compound").trajectory, 1.0,
                                  settings.platform.simulation.control_period, settings.control.trajectory)
    raw = serialization.serialize_message(ros.fill_desired(ros.desired_message(), 10**9 + 123 * 10**6, 123, traj.reference(123)))
    a, b = convert.desired(cdr.JointTrajectoryView(raw)), convert.desired(deserialize_message(raw, JointTrajectory))
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    with pytest.raises(cdr.CdrError):
        cdr.JointStateView(b"\x00\x00\x00\x00" + raw[4:])       # big-endian header: refused


def test_cdr_encoders_write_what_rclpy_reads_as_the_filled_message():
    """The 1 kHz publishers' CDR bytes (ros.encode_*) deserialise, in rclpy, to exactly the message
    the fill_* writers build from the same numbers (names, frame_id, stamp, every array)."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory
    from rps3.config.scenario import load_scenario
    from rps3.experiment import Settings, geometry_of
    from rps3.trajectory import build_joint_trajectory
    rng = np.random.default_rng(1)
    rods, p_a, p_b, u, theta, theta_b = (rng.random(3), rng.random(3) * 6e5, rng.random(3) * 6e5,
                                         rng.random(3) * 10, rng.normal(size=(3, 3)), rng.random(3))
    truth = rng.normal(size=len(c.GROUND_TRUTH_NAMES))
    stamp = 7 * 10**9 + 123_456_789
    cases = [
        (c.ROD_NAMES, lambda e: ros.encode_joint_states(e, stamp, rods), lambda m: ros.fill_joint_states(m, stamp, rods)),
        (c.PRESSURE_NAMES, lambda e: ros.encode_pressures(e, stamp, p_a, p_b, 7e5),
         lambda m: ros.fill_pressures(m, stamp, p_a, p_b, 7e5)),
        (c.ESTIMATE_NAMES, lambda e: ros.encode_estimates(e, stamp, theta, theta_b),
         lambda m: ros.fill_estimates(m, stamp, theta, theta_b)),
        (c.GROUND_TRUTH_NAMES, lambda e: ros.encode_vector(e, stamp, truth), lambda m: ros.fill_vector(m, stamp, truth)),
    ]
    cases += [(c.VALVE_NAMES, lambda e, n=epoch: ros.encode_valve_voltages(e, stamp, u, n),
               lambda m, n=epoch: ros.fill_valve_voltages(m, stamp, u, n)) for epoch in (0, 7, 123456)]
    for names, encode, fill in cases:
        raw = encode(ros.state_encoder(names))
        assert deserialize_message(raw, JointState) == fill(ros.named_state(names)), names
        assert cdr.JointStateView(raw).name == tuple(names)
    settings = Settings.default()
    traj = build_joint_trajectory(geometry_of(settings.platform), load_scenario("compound").trajectory, 1.0,
                                  settings.platform.simulation.control_period, settings.control.trajectory)
    for k in (0, 123, 999):
        raw = ros.encode_desired(ros.desired_encoder(), stamp, k, traj.reference(k))
        assert deserialize_message(raw, JointTrajectory) == ros.fill_desired(ros.desired_message(), stamp, k,
                                                                              traj.reference(k))
    # a whole plan encoded at once is, sample by sample, the single encoder's bytes; an episode
    # longer than its plan holds the plan's last sample, as JointTrajectory.reference clamps
    for start in (0, stamp // c.CONTROL_PERIOD_NS * c.CONTROL_PERIOD_NS):
        episode = c.Episode(0, "tracking", "ARC", "50kg", 0, traj.time.size + 50, start)
        plan = ros.encode_plan(ros.desired_encoder(), episode, traj)
        assert plan.shape[0] == episode.samples
        for k in range(episode.samples):
            assert plan[k].tobytes() == ros.encode_desired(ros.desired_encoder(), episode.stamp_ns(k), k,
                                                           traj.reference(k)), k
        block = ros.encode_plan(ros.desired_encoder(), episode, traj, 100, 300)
        assert block.tobytes() == plan[100:400].tobytes()
        assert ros.encode_plan(ros.desired_encoder(), episode, traj, episode.samples - 10, 300).shape[0] == 10
