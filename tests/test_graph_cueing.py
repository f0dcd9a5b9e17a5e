"""Issue 16 on the graph: ``rps3 launch --cueing FILE`` runs the tracking from a vehicle's telemetry.

Every node computes the motion cueing of the file as it computes a scenario's trajectory
(rps3.cueing_input.cued_trajectory), so the lockstep graph follows the cued reference and equals
the in-process runner on it. Starts ROS 2 processes in the test session's own DDS domain
(tests/conftest.py), loopback only.
"""
import subprocess
import sys

import numpy as np
import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

pytest.importorskip("rclpy")
from rps3_graph.run import RunOptions, scenario_of, settings_of  # noqa: E402

DURATION = 12.0          # s of the sample drive (its braking); Eq. 52's window is the last 10 s


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    from rps3.config.cueing import load_cueing_config
    from rps3.cueing_input import write_csv
    from rps3.cueing_quality import sample_drive
    path = tmp_path_factory.mktemp("cueing") / "drive.csv"
    d = sample_drive(gravity=load_cueing_config().gravity)
    write_csv(path, d.time, d.acceleration, d.angular_rate, d.attitude)
    return path


def test_the_graph_follows_the_cueing_of_a_telemetry_file_as_the_in_process_runner(drive, tmp_path):
    """ARC on the cued sample drive, lockstep: the plan every node follows is the drive's motion
    cueing, not the scenario's sines; the bag equals the in-process runner on that trajectory, to
    the bit; the platform tracks it (rms error on every axis a small fraction of the largest
    motion, and of its own on the axis that moves most); and the analysis reports the cueing
    against the vehicle for the cued reference and for the posture reached, which give the
    occupant about the same longitudinal cue (the drive brakes: f_x)."""
    from rps3.commands.analyze import analyze_bag
    from rps3.cueing_input import cued_trajectory
    from rps3.experiment import run_tracking, trajectory_for
    from rps3.launcher import Platform, run_graph
    run = tmp_path / "run"
    options = RunOptions(duration=DURATION, cueing=str(drive))
    run_graph(options, ["ARC"], run, [Platform("", run / "bag")], timeout=300, progress=lambda _: None)
    result, stats = analyze_bag(run / "bag")
    graph = result.records["ARC"]
    settings, scenario = settings_of(options), scenario_of(options)
    cued = cued_trajectory(str(drive), settings, len(graph.time))
    sines = trajectory_for(settings, scenario.trajectory, scenario.duration)
    assert np.array_equal(graph.posture_desired, cued.posture)
    assert np.ptp(cued.posture, axis=0).max() > 0.01 and not np.allclose(cued.posture, sines.posture)
    ref = run_tracking("ARC", settings, cued, scenario.load, scenario.seed)
    for field in ("posture", "rod_measured", "voltage", "posture_desired"):
        assert np.array_equal(getattr(graph, field), getattr(ref, field)), field
    # (braking: tilt coordination pitches the board; roll and heave stay at neutral)
    rms = np.sqrt(np.mean(graph.error ** 2, axis=0))
    span = np.ptp(graph.posture_desired, axis=0)
    assert np.all(rms < 0.2 * span.max()) and rms[span.argmax()] < 0.1 * span.max(), (rms, span)
    cueing = stats["cueing"]["ARC"]
    assert set(cueing["cued"]["channels"]) == set(cueing["reached"]) == {"f_x", "f_y", "f_z", "w_x", "w_y", "w_z"}
    cued, reached = cueing["cued"]["channels"]["f_x"], cueing["reached"]["f_x"]
    assert cued["perceived_correlation"] > 0.3
    assert abs(reached["perceived_correlation"] - cued["perceived_correlation"]) < 0.1, (cued, reached)


def test_a_telemetry_file_that_cannot_be_read_is_refused_before_any_node_starts(tmp_path):
    missing = tmp_path / "nowhere.csv"
    bad = tmp_path / "bad.csv"
    bad.write_text("time,ax\n0.0,1.0\n")
    for path in (missing, bad):
        out = subprocess.run([sys.executable, "-m", "rps3.cli", "launch", "--cueing", str(path), "--bags",
                              str(tmp_path / "bags")], capture_output=True, text=True, timeout=120)
        assert out.returncode == 2, out.stderr
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("rps3 launch:") and path.name in lines[0], out.stderr
        assert not (tmp_path / "bags").exists()


def test_live_telemetry_over_udp_drives_the_real_time_graph(tmp_path):
    """``--cueing udp:PORT`` on the wall clock: the cueing node stands in for the trajectory node and
    cues the packets as they come (the sample drive, sent as a sim-rig tool sends it); the
    controller follows desired(k) as it arrives, with no plan. The run completes, the reference
    moves as the drive's braking pitches the board, and the platform follows it within a generous
    bound (the real-time graph's holds are issue 12's; the tracking latch is set out of the way as
    in the kill tests). The cueing node reports on /diagnostics each packet's latency to its
    reference and to the valve command that carried it; the bag holds the telemetry it took
    (vehicle_motion), and the analysis judges the platform against that vehicle."""
    import socket
    import threading

    from rps3.bag import read_messages
    from rps3.commands.analyze import analyze_bag
    from rps3.config.cueing import load_cueing_config
    from rps3.cueing_input import play_telemetry, read_imu_bag
    from rps3.cueing_quality import sample_drive
    from rps3.launcher import Platform, run_graph
    from test_graph_kill import _parameters, _without_the_tracking_latch

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    samples = sample_drive(gravity=load_cueing_config().gravity).samples()
    stop = threading.Event()
    thread = play_telemetry(samples, "127.0.0.1", port, stop)
    run = tmp_path / "run"
    try:
        run_graph(RunOptions(clock_mode="real_time", duration=12.0, cueing=f"udp:{port}"), ["ARC"], run,
                  [Platform("", run / "bag")], timeout=300, progress=lambda _: None,
                  node_parameters=_parameters(_without_the_tracking_latch(tmp_path)))
    finally:
        stop.set()
        thread.join(timeout=5)
    result, _ = analyze_bag(run / "bag")
    graph = result.records["ARC"]
    span = np.ptp(graph.posture_desired, axis=0)
    assert span[1] > 0.02, f"the cued reference hardly moved: {span}"
    error = np.abs(graph.error)
    assert np.median(error[:, 1]) < 0.2 * span[1], (np.median(error, axis=0), span)
    reports = [{kv.key: kv.value for kv in status.values}
               for _, _, msg in read_messages(run / "bag", {"/diagnostics"}) for status in msg.status
               if status.name.endswith("trajectory")]
    latency = {k: v for k, v in reports[-1].items() if k.startswith("latency.")}
    assert int(latency["latency.end_to_end_samples"]) > 100, latency
    assert float(latency["latency.end_to_end_p50_ms"]) > float(latency["latency.reference_p50_ms"]), latency
    # the bag holds the telemetry the cueing took, as the vehicle sent it, and the analysis judges
    # the platform against it
    vehicle = [msg for _, _, msg in read_messages(run / "bag", {"/vehicle_motion"})]
    sent = {round(s.time, 6): s for s in samples}
    assert len(vehicle) > 100 and all(m.header.frame_id == "vehicle" for m in vehicle)
    forces = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z] for m in vehicle])
    assert np.isin(np.round(forces[:, 0], 9), np.round([s.specific_force[0] for s in sent.values()], 9)).all()
    assert len(read_imu_bag(run / "bag", "/vehicle_motion")) == len(vehicle)     # a telemetry source itself
    # (which part of the drive the 12 s episode gets depends on the start-up: cued f_x correlates
    # 0.29-0.42 with the vehicle's here) the platform reached gives the occupant the cue the
    # reference gave
    cueing = result.cueing["ARC"]
    cued, reached = cueing["cued"]["channels"]["f_x"], cueing["reached"]["f_x"]
    assert cued["perceived_correlation"] > 0.0, cued
    assert abs(reached["perceived_correlation"] - cued["perceived_correlation"]) < 0.1, (cued, reached)
    assert "max_tilt_rate_deg_s" not in cueing["cued"]["workspace"]      # not on the wire
    print(f"\nlive cueing: reference span {np.round(span, 4)} (rad, rad, m), median |error| "
          f"{np.round(np.median(error, axis=0), 5)}; the cueing node's last latency report: {latency}; "
          f"f_x perceived correlation cued {cued['perceived_correlation']:.3f}, "
          f"reached {reached['perceived_correlation']:.3f}")
