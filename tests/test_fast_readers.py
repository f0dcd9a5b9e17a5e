"""The controller-side nodes' fast readers of the 1 kHz streams (rps3_controller.nodes_common).

A fast reader must never change what a payload means: whatever it returns is what the full reader
(rps3_msgs_py.cdr view + rps3_msgs_py.convert) returns for the same bytes, and a payload the full
reader refuses (naming the field) is never accepted by it. Payloads are serialised by rclpy (what
the middleware delivers), then corrupted: non-finite values, wrong names and lengths, values out of
range, every truncation, random byte flips.
"""
import math

import numpy as np
import pytest

pytest.importorskip("rclpy")
from rclpy.serialization import serialize_message  # noqa: E402

from rps3_msgs_py import cdr, contract as c, convert, ros  # noqa: E402
from rps3_controller import nodes_common as nc  # noqa: E402

LOW, HIGH = 0.0, 10.0


def command_decode(msg):
    return convert.valve_voltages(msg, LOW, HIGH)


STATE_STREAMS = {
    "rods": (nc.FAST_READERS[(cdr.JointStateView, convert.rod_positions)], convert.rod_positions,
             c.ROD_NAMES, "position", 3),
    "pressures": (nc.FAST_READERS[(cdr.JointStateView, convert.pressures)], convert.pressures,
                  c.PRESSURE_NAMES, "effort", 7),
    "estimates": (nc.FAST_READERS[(cdr.JointStateView, convert.estimates)], convert.estimates,
                  c.ESTIMATE_NAMES, "position", len(c.ESTIMATE_NAMES)),
    "commands": (nc.command_reader(LOW, HIGH), command_decode, c.VALVE_NAMES, "effort", 3),
}


def full_read(view, decode, raw):
    """What EpisodeNode.store's full path makes of ``raw``: ("ok", stamp, value) or ("refused", text)."""
    try:
        msg = view(raw)
        return "ok", msg.stamp, decode(msg)
    except nc._MALFORMED as exc:
        return "refused", str(exc)


def same_value(a, b) -> bool:
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(same_value(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same_value(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return (isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
                and a.tobytes() == b.tobytes())
    return type(a) is type(b) and a == b


def check_agrees(reader, view, decode, raw) -> str:
    """Asserts the fast reader agrees with the full one; returns which path decided."""
    full = full_read(view, decode, raw)
    try:
        fast = reader.read(raw)
    except nc._MALFORMED:
        assert full[0] == "refused", (raw, full)
        return "fast refused"
    if fast is None:
        return "full"
    assert full[0] == "ok", (raw, full, fast)
    assert fast[0] == full[1]
    assert same_value(fast[1], full[2]), (fast, full)
    return "fast"


def state_payload(names, field, values, stamp=1_234_000_000, frame_id="", other=()):
    msg = ros.named_state(names)
    msg.header.frame_id = frame_id
    ros.set_stamp(msg.header, stamp)
    setattr(msg, field, ros.doubles(values))
    for name, extra in other:
        setattr(msg, name, ros.doubles(extra))
    return serialize_message(msg)


def corruptions(raw: bytes, rng):
    for cut in range(len(raw)):
        yield raw[:cut]
    for _ in range(300):
        data = bytearray(raw)
        for _ in range(rng.integers(1, 4)):
            data[rng.integers(len(data))] = rng.integers(256)
        yield bytes(data)


@pytest.mark.parametrize("stream", sorted(STATE_STREAMS))
def test_a_well_formed_sample_is_read_fast_and_as_the_full_reader_reads_it(stream):
    reader, decode, names, field, length = STATE_STREAMS[stream]
    rng = np.random.default_rng(1)
    for frame_id in ("", "epoch:1797074902279936614", "x"):
        for other in ((), (("velocity", rng.normal(size=5)),)):
            values = rng.uniform(LOW, HIGH, length)
            raw = state_payload(names, field, values, frame_id=frame_id, other=other)
            assert check_agrees(reader, cdr.JointStateView, decode, raw) == "fast"


@pytest.mark.parametrize("stream", sorted(STATE_STREAMS))
def test_a_bad_sample_is_never_accepted_by_the_fast_reader(stream):
    reader, decode, names, field, length = STATE_STREAMS[stream]
    rng = np.random.default_rng(2)
    good = rng.uniform(LOW, HIGH, length)
    bad_values = []
    for bad in (math.nan, math.inf, -math.inf, HIGH + 1.0, LOW - 1.0, 1e308):
        v = good.copy()
        v[rng.integers(length)] = bad
        bad_values.append(v)
    overflow = np.full(length, 1.5e308)            # finite, but their sum is not
    cases = [state_payload(names, field, v) for v in bad_values + [overflow]]
    cases += [state_payload(names, field, good[:-1]), state_payload(names, field, np.append(good, 1.0)),
              state_payload(names[::-1], field, good), state_payload(names[:-1], field, good),
              state_payload(tuple(n.upper() for n in names), field, good),
              state_payload(names, "velocity" if field != "velocity" else "effort", good)]
    seen = set()
    for raw in cases:
        seen.add(check_agrees(reader, cdr.JointStateView, decode, raw))
    for raw in corruptions(state_payload(names, field, good, frame_id="epoch:7"), rng):
        seen.add(check_agrees(reader, cdr.JointStateView, decode, raw))
    assert "full" in seen


def test_out_of_range_and_non_finite_commands_are_refused_naming_the_field():
    reader = nc.command_reader(LOW, HIGH)
    for bad, text in ((11.0, "valve_voltages.effort[1] = 11 V: must be in 0-10 V"),
                      (math.nan, "valve_voltages.effort[1] = nan: must be finite")):
        raw = state_payload(c.VALVE_NAMES, "effort", [5.0, bad, 5.0], frame_id="epoch:3")
        assert reader.read(raw) is None
        assert full_read(cdr.JointStateView, command_decode, raw) == ("refused", text)


def desired_payload(values, names=c.DESIRED_NAMES, points=1, k=17, frame_id=""):
    msg = ros.desired_message()
    msg.joint_names = list(names)
    msg.header.frame_id = frame_id
    ros.set_stamp(msg.header, 5_000_000_000 + k * c.CONTROL_PERIOD_NS)
    p = msg.points[0]
    p.positions, p.velocities, p.accelerations, p.effort = (ros.doubles(v) for v in values)
    from builtin_interfaces.msg import Duration
    p.time_from_start = Duration(sec=k // 1000, nanosec=(k % 1000) * 1_000_000)
    msg.points = msg.points * points
    return serialize_message(msg)


def test_desired_is_read_fast_and_bad_desired_falls_back_to_the_full_reader():
    reader = nc.FAST_READERS[(cdr.JointTrajectoryView, convert.desired)]
    view, decode = cdr.JointTrajectoryView, convert.desired
    rng = np.random.default_rng(3)
    good = [rng.normal(size=6) for _ in range(4)]
    for k in (0, 17, 12345):
        for frame_id in ("", "map"):
            assert check_agrees(reader, view, decode, desired_payload(good, k=k, frame_id=frame_id)) == "fast"
    cases = []
    for bad in (math.nan, math.inf):
        values = [v.copy() for v in good]
        values[rng.integers(4)][rng.integers(6)] = bad
        cases.append(desired_payload(values))
    cases += [desired_payload(good, points=2), desired_payload(good, points=0),
              desired_payload([v[:5] for v in good]), desired_payload(good, names=c.DESIRED_NAMES[::-1])]
    for raw in cases:
        assert check_agrees(reader, view, decode, raw) == "full"
        assert full_read(view, decode, raw)[0] == "refused"
    for raw in corruptions(desired_payload(good), rng):
        check_agrees(reader, view, decode, raw)


def test_padding_and_nul_bytes_are_not_part_of_the_names():
    """Fast DDS leaves alignment padding uninitialised: the names match whatever it holds."""
    raw = bytearray(state_payload(c.PRESSURE_NAMES, "effort", np.full(7, 5e5)))
    start = raw.index(b"chamber_a_1")
    # "chamber_a_1" + NUL is 12 bytes: no padding; "supply" + NUL is 7: one pad byte follows
    supply = raw.index(b"supply")
    raw[supply + 7] = 0xAB
    raw[start + 11] = ord("?")          # the NUL, which the full reader drops unread
    reader = nc.FAST_READERS[(cdr.JointStateView, convert.pressures)]
    assert check_agrees(reader, cdr.JointStateView, convert.pressures, bytes(raw)) == "fast"


def test_a_truncated_or_undecodable_payload_is_refused_not_raised():
    """EpisodeNode.store's refusal set covers what the full reader raises on a broken buffer."""
    raw = state_payload(c.ROD_NAMES, "position", [0.0, 0.0, 0.0], frame_id="ab")
    assert full_read(cdr.JointStateView, convert.rod_positions, raw[:14])[0] == "refused"
    bad_utf8 = raw.replace(b"ab\x00", b"\xff\xfe\x00")
    verdict, text = full_read(cdr.JointStateView, convert.rod_positions, bad_utf8)
    assert verdict == "refused" and "not UTF-8" in text
    assert STATE_STREAMS["rods"][0].read(bad_utf8) is None          # left to the full reader
    # cut anywhere, the payload is refused (a CdrError naming the field, never another exception),
    # or read as the whole one when the cut only took the serialiser's trailing bytes
    whole = full_read(cdr.JointStateView, convert.rod_positions, raw)
    verdicts = [full_read(cdr.JointStateView, convert.rod_positions, raw[:size]) for size in range(len(raw))]
    assert all(v[0] == "refused" or same_value(v, whole) for v in verdicts)
    assert sum(v[0] == "refused" for v in verdicts) >= len(raw) - 8


@pytest.fixture
def estimator_node():
    import rclpy
    rclpy.init(args=["--ros-args", "-p", "duration:=1.0"])
    from rps3_controller.estimator_node import EstimatorNode
    node = EstimatorNode()
    yield node
    node.destroy_node()
    rclpy.shutdown()


def test_the_node_boundary_stores_good_samples_and_refuses_bad_ones_naming_the_field(estimator_node):
    """EpisodeNode.store on the estimator's three 1 kHz streams: a good sample lands in its buffer
    under its stamp, a bad one is counted and logged (never raised), the field named."""
    node = estimator_node
    refused = []
    node.reject = lambda exc: refused.append(str(exc))
    stamp = 3_000_000_000
    node.on_rods(state_payload(c.ROD_NAMES, "position", [0.01, -0.02, 0.03], stamp=stamp))
    node.on_pressures(state_payload(c.PRESSURE_NAMES, "effort", [3e5] * 6 + [7e5], stamp=stamp))
    node.on_command(state_payload(c.VALVE_NAMES, "effort", [5.0, 5.5, 4.5], stamp=stamp,
                                  frame_id="epoch:12"))
    assert refused == []
    assert node.rods[stamp].tolist() == [0.01, -0.02, 0.03]
    assert node.pressures[stamp][2] == 7e5 and node.commands[stamp].tolist() == [5.0, 5.5, 4.5]
    bad = [(node.on_rods, state_payload(c.ROD_NAMES, "position", [0.0, math.nan, 0.0], stamp=stamp + 1),
            "joint_states.position[1]"),
           (node.on_pressures, state_payload(c.PRESSURE_NAMES, "effort", [3e5] * 6, stamp=stamp + 1),
            "pressures.effort: expected 7 values"),
           (node.on_command, state_payload(c.VALVE_NAMES, "effort", [5.0, 12.0, 5.0], stamp=stamp + 1),
            "valve_voltages.effort[1] = 12 V"),
           (node.on_command, state_payload(c.ROD_NAMES, "effort", [5.0] * 3, stamp=stamp + 1),
            "valve_voltages.name"),
           (node.on_rods, state_payload(c.ROD_NAMES, "position", [0.0] * 3)[:30], "truncated string at byte"),
           (node.on_rods, b"\x00\x01\x00\x00" + bytes(4), "not a little-endian CDR payload")]
    for callback, raw, field in bad:
        callback(raw)
        assert field in refused[-1], (field, refused[-1])
    assert len(refused) == len(bad)
    assert stamp + 1 not in node.rods and stamp + 1 not in node.pressures and stamp + 1 not in node.commands
