"""The graph contract (rps3_msgs_py): names, layouts, QoS compatibility, converters, episodes."""
import math
import re
from pathlib import Path

import numpy as np
import pytest

from rps3_msgs_py import contract as c
from rps3_msgs_py import convert

ros = pytest.importorskip("rps3_msgs_py.ros")
REPO = Path(__file__).resolve().parents[1]


def test_topic_names_are_relative_except_ros_conventions():
    for topic in c.TOPICS:
        if topic.name in ("/clock", "/diagnostics"):
            continue
        assert not topic.name.startswith("/"), topic.name
        assert re.fullmatch(r"[a-z][a-z0-9_]*", topic.name), topic.name
    assert len({t.name for t in c.TOPICS}) == len(c.TOPICS)
    assert c.full_name(c.JOINT_STATES, "/p2") == "/p2/joint_states"
    assert c.full_name(c.CLOCK, "p2") == "/clock"
    assert c.clock_remap("p2") == ["-r", "/clock:=/p2/clock"]


def test_no_node_repeats_a_topic_string():
    """Only the contract spells topic names; every node and tool takes them from it."""
    names = {t.name for t in c.TOPICS} | {t.name.lstrip("/") for t in c.TOPICS} | {c.IDENTIFY_SERVICE}
    offenders = []
    files = [p for d in ("rps3_plant", "rps3_controller", "rps3_identification", "rps3_msgs_py")
             for p in (REPO / d).rglob("*.py") if p.name != "contract.py" and "build" not in p.parts]
    files += [REPO / "src/rps3" / f for f in ("bag.py", "launcher.py", "commands/launch.py", "commands/demo.py",
                                              "commands/analyze.py", "commands/bag.py", "benchmarks/graph.py")]
    files = [p for p in files if p.exists()]
    for path in files:
        for literal in re.findall(r"[\"']([a-z_/]+)[\"']", path.read_text()):
            if literal in names and literal not in ("episode", "load", "seed", "phase", "estimated",
                                                    "mass", "supply"):
                offenders.append(f"{path.relative_to(REPO)}: {literal!r}")
    assert not offenders, offenders


def _compatible(pub, sub):
    from rclpy.qos import QoSCompatibility, qos_check_compatible
    return qos_check_compatible(pub, sub)[0] != QoSCompatibility.ERROR


@pytest.mark.parametrize("mode", c.CLOCK_MODES)
def test_every_subscriber_profile_matches_its_publisher(mode):
    for topic in c.TOPICS:
        offered = ros.topic_qos(topic, mode)
        assert _compatible(offered, ros.topic_qos(topic, mode)), topic.name
        assert _compatible(offered, ros.topic_qos(topic, mode, recorder=True)), topic.name


def test_qos_profiles_follow_the_clock_mode():
    lock, real = c.qos_for(c.VALVE_VOLTAGES, "lockstep"), c.qos_for(c.VALVE_VOLTAGES, "real_time")
    assert (lock.reliability, lock.durability) == ("reliable", "transient_local") and lock.depth > 1
    assert (real.reliability, real.depth) == ("best_effort", 1)
    for mode in c.CLOCK_MODES:
        latched = c.qos_for(c.INITIAL_PARAMETERS, mode)
        assert (latched.reliability, latched.durability) == ("reliable", "transient_local")
    with pytest.raises(ValueError, match="clock_mode"):
        c.qos_for(c.JOINT_STATES, "wall")


def test_state_and_command_round_trip_exactly():
    rng = np.random.default_rng(3)
    rods, p_a, p_b = rng.normal(size=3) * 0.05, 4e5 + rng.random(3) * 1e5, 3e5 + rng.random(3) * 1e5
    stamp = c.sample_stamp_ns(1_000_000_000, 1234)
    msg = ros.fill_joint_states(ros.named_state(c.ROD_NAMES), stamp, rods)
    assert convert.stamp_ns(msg) == stamp == 2_234_000_000
    assert np.array_equal(convert.rod_positions(msg), rods)
    pa, pb, ps = convert.pressures(ros.fill_pressures(ros.named_state(c.PRESSURE_NAMES), stamp, p_a, p_b, 7e5))
    assert np.array_equal(pa, p_a) and np.array_equal(pb, p_b) and ps == 7e5
    u = np.array([4.2, 5.02, 9.99])
    assert np.array_equal(convert.valve_voltages(ros.fill_valve_voltages(ros.named_state(c.VALVE_NAMES), stamp, u)), u)
    theta = rng.normal(size=(3, 3)) * 100
    load = np.array([-12.5, 0.3, -0.2, 4.0])
    th, tb, ld = convert.estimates(ros.fill_estimates(ros.named_state(c.ESTIMATE_NAMES), stamp,
                                                      theta, [1.0, 2, 3], load))
    assert np.array_equal(th, theta) and np.array_equal(tb, [1, 2, 3]) and np.array_equal(ld, load)


def test_desired_carries_rods_posture_and_three_derivatives():
    from rps3.config.scenario import load_scenario
    from rps3.experiment import Settings, geometry_of
    from rps3.trajectory import build_joint_trajectory
    settings = Settings.default()
    scenario = load_scenario("compound")
    traj = build_joint_trajectory(geometry_of(settings.platform), scenario.trajectory, 2.0,
                                  settings.platform.simulation.control_period, settings.control.trajectory)
    k = 1500
    msg = ros.fill_desired(ros.desired_message(), c.sample_stamp_ns(0, k), k, traj.reference(k))
    d = convert.desired(msg)
    assert d["time_from_start_ns"] == k * c.CONTROL_PERIOD_NS
    for key, arr in (("position", traj.position), ("velocity", traj.velocity),
                     ("acceleration", traj.acceleration), ("jerk", traj.jerk), ("posture", traj.posture),
                     ("posture_dot", traj.posture_dot), ("posture_dddot", traj.posture_dddot)):
        assert np.array_equal(d[key], arr[k]), key


def test_malformed_messages_are_refused_naming_the_field():
    good = ros.named_state(c.VALVE_NAMES)
    ros.fill_valve_voltages(good, 0, [5.0, 5.0, 5.0])
    bad = ros.named_state(c.VALVE_NAMES)
    ros.fill_valve_voltages(bad, 0, [5.0, math.nan, 5.0])
    with pytest.raises(convert.MessageLayoutError, match=r"valve_voltages.effort\[1\]"):
        convert.valve_voltages(bad)
    ros.fill_valve_voltages(bad, 0, [5.0, 5.0, 10.5])
    with pytest.raises(convert.MessageLayoutError, match=r"effort\[2\] = 10.5 V: must be in 0-10 V"):
        convert.valve_voltages(bad)
    short = ros.named_state(c.VALVE_NAMES)
    ros.fill_valve_voltages(short, 0, [5.0, 5.0])
    with pytest.raises(convert.MessageLayoutError, match="expected 3 values, got 2"):
        convert.valve_voltages(short)
    renamed = ros.named_state(("valve_1", "valve_3", "valve_2"))
    ros.fill_valve_voltages(renamed, 0, [5.0, 5.0, 5.0])
    with pytest.raises(convert.MessageLayoutError, match="valve_voltages.name"):
        convert.valve_voltages(renamed)
    assert np.array_equal(convert.valve_voltages(good), [5.0, 5.0, 5.0])


def test_episode_grid_and_json():
    e = c.Episode(2, "tracking", "ARCPI", "50kg", 0, 3001, 33_000_000_000, identification=0,
                  initial_posture=(0.01, -0.02, 0.003))
    assert c.Episode.from_json(e.to_json()) == e
    assert e.end_ns == 36_000_000_000
    assert e.index_of(e.stamp_ns(17)) == 17
    assert e.index_of(e.start_ns - c.CONTROL_PERIOD_NS) is None and e.index_of(e.end_ns + 1) is None
    with pytest.raises(ValueError, match="1 ms grid"):
        e.index_of(e.start_ns + 500)
    with pytest.raises(ValueError, match="unknown keys"):
        c.Episode.from_json('{"index": 0, "colour": 1}')
    with pytest.raises(ValueError, match="episode.phase"):
        c.Episode(0, "warmup", "PID", "50kg", 0, 10, 0)


def test_schedule_follows_the_in_process_protocol():
    from rps3_graph.run import RunOptions, episodes, scenario_of, settings_of
    options = RunOptions(duration=3.0, identification_duration=6.0)
    settings, scenario = settings_of(options), scenario_of(options)
    plan = episodes(scenario, settings, ["ARC", "ARCPI"])
    assert [e.phase for e in plan] == ["identification", "tracking", "tracking"]
    ident, arc, arcpi = plan
    assert (ident.controller, ident.seed, ident.load) == ("PID", scenario.seed + 1000, scenario.told_load)
    assert ident.samples == 6001 and arc.samples == arcpi.samples == 3001
    assert arcpi.identification == 0 and arc.identification == -1 and plan[-1].final
    assert ident.end_ns < arc.start_ns and arc.end_ns < arcpi.start_ns
    assert all(e.start_ns % 1_000_000_000 == 0 and e.start_ns > 0 for e in plan)
    assert episodes(scenario, settings, ["PID"])[0].phase == "tracking"


def test_ground_truth_vector_puts_each_named_field_of_the_plant_state_in_its_place():
    from rps3.config.platform import load_platform_config
    from rps3.plant import Plant
    cfg = load_platform_config()
    plant = Plant(cfg, cfg.load("50kg"), seed=3)
    plant.reset(np.array([0.02, -0.01, 0.005]))
    for _ in range(50):
        plant.step(np.array([6.5, 4.0, 5.5]))         # moving: every field differs from rest
    truth = plant.ground_truth()
    vector = convert.ground_truth_vector(truth)
    assert vector.shape == (len(c.GROUND_TRUTH_NAMES),)
    for j, (name, attr, i) in enumerate(c.GROUND_TRUTH_FIELDS):
        value = getattr(truth, attr)
        assert vector[j] == (value if i is None else value[i]), name
    with pytest.raises(ValueError, match="GROUND_TRUTH_FIELDS"):
        convert._whole_attributes([("a", "a", 0), ("b", "b", 1)])
