"""The in-process runner: determinism, the tables.json interface, identification, the paper's ordering."""
import json

import pytest

from rps3.commands.experiment import format_tables, tables_json
from rps3.config.scenario import load_scenario
from rps3.experiment import Settings, run_experiment, run_identification, run_matrix

AXES = ("roll", "pitch", "heave")


@pytest.fixture(scope="module")
def settings():
    return Settings.default()


def test_same_seed_gives_identical_tables(settings):
    scenario = load_scenario("compound").with_options(duration=10.0, controllers=("SMC", "ARC"))
    first = tables_json([run_experiment(scenario, settings, keep_records=False)])
    second = tables_json(run_matrix([scenario], jobs=2, keep_record=False))
    assert json.dumps(first, sort_keys=True) == json.dumps(second, sort_keys=True)
    other = tables_json([run_experiment(scenario.with_options(seed=7), settings, keep_records=False)])
    assert json.dumps(first["runs"][0]["controllers"]) != json.dumps(other["runs"][0]["controllers"])


def test_tables_json_follows_the_documented_schema(settings):
    scenario = load_scenario("heave").with_options(duration=10.0, controllers=("PID",), load="20kg")
    result = run_experiment(scenario, settings, keep_records=False)
    tables = json.loads(json.dumps(tables_json([result])))
    run = tables["runs"][0]
    assert run["scenario"] == "heave" and run["load_kg"] == 20.0 and run["seed"] == 0
    entry = run["controllers"]["PID"]
    for axis in AXES:
        assert set(entry[axis]) >= {"e_F", "e_rms", "e_F_rel", "e_rms_rel", "amplitude"}
    assert entry["roll"]["e_rms_rel"] is None                  # roll does not move in `heave`
    assert entry["heave"]["amplitude"] == pytest.approx(0.045, rel=1e-3)     # A_m: half of 90 mm
    assert entry["heave"]["peak_to_peak"] == pytest.approx(0.09, rel=1e-3)
    assert entry["heave"]["e_rms_rel"] == pytest.approx(2 * entry["heave"]["e_rms_rel_peak_to_peak"])
    assert "identification" in run
    assert "Table 4" in format_tables(result)


@pytest.mark.slow
def test_identification_recovers_mass_first_moments_and_friction(settings):
    outcome = run_identification(settings, load_scenario("compound"))
    rel = outcome.relative_errors
    assert rel["mass"][0] < 0.05
    assert rel["first_moment_vector"] < 0.05
    assert max(rel["viscous"]) < 0.05 and max(rel["coulomb"]) < 0.05


@pytest.mark.slow
def test_paper_ordering_smc_arc_arcpi_at_50kg_compound(settings):
    """Tables 3-4's ordering on our plant (shortened to 25 s, so ARC has less time to adapt than in
    the 40 s protocol, which only favours ARCPI less than the paper's)."""
    scenario = load_scenario("compound").with_options(duration=25.0, controllers=("SMC", "ARC", "ARCPI"))
    result = run_experiment(scenario, settings, keep_records=False)
    c = result.controllers
    for axis in AXES:
        assert c["SMC"].errors[axis]["e_rms"] > c["ARC"].errors[axis]["e_rms"] > c["ARCPI"].errors[axis]["e_rms"]
        assert c["ARCPI"].errors[axis]["e_rms_rel"] < dict(zip(AXES, (0.0057, 0.0063, 0.0060)))[axis]
