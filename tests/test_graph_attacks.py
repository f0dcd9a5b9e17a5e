"""The attack summary (``./rps3 faults attacks``, rps3_plant.attacks) against a live real-time graph:
every class is refused and counted, no command of the attacker reaches a valve, the e-stop stays
latched through unsigned resets, and a second writer on valve_voltages turns the plant's
/diagnostics to ERROR within a few of its periods. Starts ROS 2 processes in the test session's
own DDS domain (tests/conftest.py), loopback only."""
import pytest

pytestmark = [pytest.mark.graph, pytest.mark.slow]

pytest.importorskip("rclpy")


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    from rps3_plant.attacks import format_summary, run_attacks
    out = run_attacks(tmp_path_factory.mktemp("attacks") / "run", duration=60.0, progress=lambda _: None)
    print("\n" + format_summary(out))
    return {r.name: r for r in out}


def test_every_attack_class_is_tried_and_refused(results):
    assert len(results) == 6, sorted(results)
    for name, r in results.items():
        assert r.tried > 0 and r.refused > 0, (name, r)
        assert not r.notes or r.notes == ["reached: the run's total"], (name, r.notes)


def test_nothing_of_the_attacker_reaches_a_valve(results):
    for name in ("valve commands without the key", "replayed sealed commands (50 ms late)",
                 "e-stop resets without the key"):
        assert results[name].reached == 0, (name, results[name])


def test_a_second_writer_is_an_error_within_three_diagnostics_periods(results):
    detection = results["a second writer on valve_voltages"].detection
    assert detection.endswith("(diagnostics every 1 s)"), detection
    assert float(detection.split()[0]) <= 3.0, detection
