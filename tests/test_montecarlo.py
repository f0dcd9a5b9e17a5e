"""rps3 montecarlo (issue 15): the envelope's draws, the plant-truth-only perturbation, the
untold occupant, the statistics, and the same campaign on local processes and on a Dask cluster."""
import json
import math

import numpy as np
import pytest

from rps3 import _plant_kernel as kern
from rps3.config.montecarlo import load_montecarlo_config
from rps3.config.platform import load_platform_config
from rps3.config.schema import ConfigError
from rps3.montecarlo import (OCCUPANT, PlantDraw, build_jobs, draw_plants, plant_platform,
                             run_campaign, summarise)
from rps3.plant import PlantModel

CFG = load_montecarlo_config()
PLATFORM = load_platform_config()
TOLD = ("geometry", "cylinder", "air", "orifice", "valve", "end_stop", "board", "sensors")


def test_plants_are_drawn_inside_the_envelope_seeded_and_independent_of_the_campaign_size():
    env = CFG.envelope
    draws = draw_plants(CFG, PLATFORM, plants=40, seed=3)
    again = draw_plants(CFG, PLATFORM, plants=5, seed=3)
    assert draws[:5] == again                                    # plant i: (seed, i) alone
    assert draws[0] != draw_plants(CFG, PLATFORM, plants=1, seed=4)[0]
    substep = PLATFORM.simulation.control_period / PLATFORM.simulation.substeps
    null = PLATFORM.valve.null_voltage
    for d in draws:
        assert all(null - 0.2 <= v <= null + 0.2 for v in d.valve_null_voltage)
        assert all(0.5 <= v <= 0.8 for v in d.valve_dead_zone)
        assert all(0.85 * 22e-6 <= a <= 1.15 * 22e-6 for a in d.valve_max_area)
        assert 1.0 <= d.valve_area_exponent <= 1.4 and 50.0 <= d.spool_frequency <= 150.0
        assert all(0.5 <= s <= 2.0 for s in d.friction_scale)
        assert 6e5 <= d.supply_pressure <= 7.5e5 and 0.7 <= d.dead_volume_scale <= 1.5
        assert 0.97 <= d.cylinder_area_scale <= 1.03 and 1.0 <= d.sensor_noise_scale <= 3.0
        assert 0.0 <= d.command_delay <= 3e-3 + 1e-12
        assert abs(d.command_delay / substep - round(d.command_delay / substep)) < 1e-9
        assert 0.0 <= d.occupant_mass <= 100.0
        assert all(lo <= c <= hi for c, lo, hi in zip(d.occupant_com, env.occupant_com_low,
                                                      env.occupant_com_high))
    # the draws spread over their ranges (not all at one end)
    delays = [d.command_delay for d in draws]
    assert min(delays) < 1e-3 and max(delays) > 2e-3
    assert len({d.seed for d in draws}) == len(draws)


def _nominal_draw():
    """A 'draw' that reproduces the configured plant carrying 50 kg."""
    vp, load = PLATFORM.valve_plant, PLATFORM.load("50kg")
    return PlantDraw(0, 0, vp.null_voltage, vp.dead_zone, vp.max_area, vp.area_exponent,
                     vp.natural_frequency, (1.0, 1.0, 1.0), PLATFORM.air.supply_pressure, 1.0, 1.0,
                     1.0, 0.0, load.mass, load.com_offset)


def test_only_the_plants_truth_is_perturbed_and_a_nominal_draw_is_the_configured_plant():
    load = PLATFORM.load("50kg")
    same = plant_platform(_nominal_draw(), PLATFORM, load.radius_of_gyration)
    np.testing.assert_array_equal(PlantModel(same, same.load(OCCUPANT)).constants,
                                  PlantModel(PLATFORM, load).constants)
    draw = draw_plants(CFG, PLATFORM, plants=1, seed=11)[0]
    perturbed = plant_platform(draw, PLATFORM, CFG.envelope.occupant_radius_of_gyration)
    for section in TOLD:                     # what a controller may read: untouched
        assert getattr(perturbed, section) == getattr(PLATFORM, section), section
    assert perturbed.simulation.control_period == PLATFORM.simulation.control_period
    model = PlantModel(perturbed, perturbed.load(OCCUPANT))
    k = model.constants
    np.testing.assert_allclose(k[kern.K_NULL:kern.K_NULL + 3], draw.valve_null_voltage)
    np.testing.assert_allclose(k[kern.K_DZ:kern.K_DZ + 3], draw.valve_dead_zone)
    assert k[kern.K_WN] == pytest.approx(2 * math.pi * draw.spool_frequency)
    assert k[kern.K_AA] == pytest.approx(PLATFORM.cylinder.bore_area * draw.cylinder_area_scale)
    assert k[kern.K_V0] == pytest.approx(PLATFORM.cylinder.dead_volume * draw.dead_volume_scale)
    np.testing.assert_allclose(k[kern.K_FV:kern.K_FV + 3],
                               np.array(PLATFORM.friction_plant.viscous) * draw.friction_scale)
    assert model.supply_pressure == pytest.approx(draw.supply_pressure)
    assert model.delay_substeps == round(draw.command_delay / 1e-4)
    assert model.mass == pytest.approx(PLATFORM.board.mass + draw.occupant_mass)


def test_the_occupant_is_carried_but_never_told():
    jobs = build_jobs(CFG, plants=2, duration=10.0, identification_duration=10.0)
    for job in jobs:
        assert job.scenario.load == OCCUPANT and job.scenario.told_load == CFG.told_load
        assert job.settings.platform == PLATFORM or job.settings.platform.loads == PLATFORM.loads
        assert OCCUPANT not in job.settings.platform.loads       # the controllers' settings
    with pytest.raises(ValueError, match="duration = 5 s: must be >= 10 s"):
        build_jobs(CFG, plants=1, duration=5.0)


def test_a_bad_envelope_is_refused_naming_the_field_and_the_limit():
    with pytest.raises(ConfigError, match=r"envelope\.command_delay\[1\] = 0\.05 s: must be <= 0\.02 s"):
        load_montecarlo_config(overrides={"envelope": {"command_delay": ["0 ms", "50 ms"]}})
    with pytest.raises(ConfigError, match=r"envelope\.occupant_mass = \[80, 20\]: low must be <= high"):
        load_montecarlo_config(overrides={"envelope": {"occupant_mass": [80, 20]}})
    with pytest.raises(ConfigError, match=r"controllers: 'LQR' unknown"):
        load_montecarlo_config(overrides={"controllers": ["LQR"]})
    with pytest.raises(ConfigError, match=r"plants = 0: must be >= 1"):
        load_montecarlo_config(overrides={"plants": 0})


def _record(index, e_rms, rail=0.0, ripple=300.0, error=None):
    if error:
        return {"index": index, "controllers": {"ARCPI": {"error": error}}}
    axes = {a: {"e_rms_rel": e_rms, "e_F_rel": 4 * e_rms, "e_rms": 0.0, "e_F": 0.0} for a in
            ("roll", "pitch", "heave")}
    return {"index": index, "controllers": {"ARCPI": {**axes, "rail_share": [rail, 0.0, 0.0],
                                                      "ripple_pa": [ripple, 0.0, 0.0],
                                                      "limit_cycle": rail > 0.01 or ripple > 2000.0}}}


def test_summary_statistics_limit_cycles_and_targets():
    records = [_record(i, 0.001 * (i + 1)) for i in range(20)]          # 0.1 % ... 2.0 %
    records[3] = _record(3, 0.004, rail=0.02)                            # on a rail 2 % of the time
    out = summarise(records, CFG, ["ARCPI"])
    c = out["controllers"]["ARCPI"]
    values = [0.001 * (i + 1) for i in range(20)]
    values[3] = 0.004
    assert c["roll"]["e_rms_rel"]["median"] == pytest.approx(np.median(values))
    assert c["roll"]["e_rms_rel"]["p95"] == pytest.approx(np.percentile(values, 95))
    assert c["roll"]["e_rms_rel"]["worst"] == pytest.approx(0.020)
    assert c["limit_cycles"] == 1 and c["limit_cycle_plants"] == [3]
    assert not out["targets"]["ARCPI roll e_rms_rel worst"]["met"]          # 2 % > 0.8 %
    assert not out["targets"]["no limit cycles (any controller, any plant)"]["met"]
    small = summarise([_record(i, 0.001) for i in range(5)], CFG, ["ARCPI"])
    assert all(t["met"] for t in small["targets"].values())
    failed = summarise([_record(0, 0.001), _record(1, 0, error="IdentificationError: x")], CFG, ["ARCPI"])
    assert failed["controllers"]["ARCPI"]["failed"] == 1
    assert not failed["targets"]["ARCPI roll e_rms_rel median"]["met"]     # a failure is no pass


def _comparable(campaign):
    return json.dumps({k: campaign[k] for k in ("campaign", "summary", "plants")}, sort_keys=True)


@pytest.fixture(scope="module")
def local_campaign():
    """Two plants, PID and ARCPI (with its identification), on two local processes."""
    return run_campaign(CFG, plants=2, seed=5, jobs=2, duration=10.0, identification_duration=10.0,
                        controllers=("PID", "ARCPI"), progress=False)


@pytest.mark.slow
def test_a_tiny_campaign_runs_each_plant_with_its_own_identification(local_campaign):
    plants = local_campaign["plants"]
    assert [p["index"] for p in plants] == [0, 1]
    for p in plants:
        ident = p["identification"]
        assert "error" not in ident
        # identified with the told 50 kg seat on board (board 24.5 kg + 50 kg), not the occupant
        assert ident["mass"] == pytest.approx(PLATFORM.board.mass + 50.0, rel=0.05)
        for name in ("PID", "ARCPI"):
            entry = p["controllers"][name]
            assert "error" not in entry, entry
            for axis in ("roll", "pitch", "heave"):
                e = entry[axis]
                assert 0 < e["e_rms_rel"] <= e["e_F_rel"]
                assert e["e_rms_rel"] == pytest.approx(2 * e["e_rms_rel_peak_to_peak"])
    assert plants[0]["identification"]["mass"] != plants[1]["identification"]["mass"]
    assert local_campaign["summary"]["controllers"]["ARCPI"]["roll"]["e_rms_rel"]["n"] == 2


@pytest.mark.slow
def test_the_same_campaign_on_a_local_dask_cluster_gives_the_same_result(local_campaign):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        remote = run_campaign(CFG, plants=2, seed=5, scheduler=cluster.scheduler_address,
                              duration=10.0, identification_duration=10.0,
                              controllers=("PID", "ARCPI"), progress=False)
    assert remote["timing"]["ran_on"].startswith("dask")
    assert _comparable(remote) == _comparable(local_campaign)


@pytest.mark.slow
def test_the_command_writes_json_and_figure(tmp_path, capsys):
    from rps3.cli import main
    code = main(["montecarlo", "--plants", "1", "--controllers", "PID", "--duration", "10",
                 "--identification-duration", "10", "--jobs", "1", "--quiet", "--out", str(tmp_path)])
    assert code == 0
    data = json.loads((tmp_path / "montecarlo.json").read_text())
    assert data["campaign"]["plants"] == 1 and "PID" in data["summary"]["controllers"]
    assert (tmp_path / "montecarlo.png").stat().st_size > 10_000
    assert "e / amplitude A_m" in capsys.readouterr().out
    assert main(["montecarlo", "--plants", "0", "--quiet", "--out", str(tmp_path)]) == 2


def test_recovery_after_a_step_is_the_time_until_the_error_is_back_in_its_band():
    from rps3.montecarlo import recovery_after_step
    t = np.arange(0.0, 10.0, 1e-3)
    e = np.zeros((t.size, 3))
    e[:, :] = 1e-4 * np.sin(2 * np.pi * 2 * t)[:, None]                     # steady tracking
    after = t >= 5.0
    e[after, 0] += 5e-3 * np.exp(-(t[after] - 5.0) / 0.2)                  # decays by e^-5 in 1 s
    e[after, 1] += np.where(t[after] < 8.0, 2e-3, 0.0)                     # out for 3 s
    rec = recovery_after_step(t, e, 5.0)
    bound = 1.5 * 1e-4
    expected = 0.2 * math.log(5e-3 / (bound - 1e-4))                         # worst case of the sine
    assert 0.2 * math.log(5e-3 / bound) - 0.01 <= rec[0] <= expected + 0.01
    assert rec[1] == pytest.approx(3.0, abs=2e-3) and rec[2] == 0.0


@pytest.mark.slow
def test_a_campaign_with_a_load_step_reports_recovery():
    campaign = run_campaign(CFG, plants=1, seed=2, jobs=1, duration=10.0, controllers=("PID",),
                            progress=False, load_step_mass=50.0, load_step_time=6.0)
    entry = campaign["plants"][0]["controllers"]["PID"]
    assert len(entry["recovery_s"]) == 3 and all(0.0 <= r <= 4.0 for r in entry["recovery_s"])
    assert any("load step recovered" in k for k in campaign["summary"]["targets"])
    assert campaign["campaign"]["load_step"]["mass"] == 50.0
    with pytest.raises(ValueError, match=r"load_step_time = 12 s: must be within \[2, 10\) s"):
        build_jobs(CFG, plants=1, duration=10.0, load_step_mass=50.0, load_step_time=12.0)
