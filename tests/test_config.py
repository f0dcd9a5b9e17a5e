"""The configuration refuses what it cannot use, naming the field and the limit."""
import math

import pytest

from rps3.config import ConfigError, load_platform_config
from rps3.config.schema import read_yaml


def test_packaged_platform_config_loads_in_si():
    cfg = load_platform_config()
    assert cfg.air.supply_pressure == pytest.approx(7e5)          # written as "7 bar"
    assert cfg.cylinder.dead_volume == pytest.approx(2e-4)         # written as "0.2 L"
    assert cfg.geometry.leg_angles[1] == pytest.approx(2 * math.pi / 3)
    assert cfg.cylinder.area_ratio == pytest.approx(0.898, abs=1e-3)  # k_area (notes)
    assert set(cfg.loads) >= {"20kg", "50kg", "75kg"}


@pytest.mark.parametrize("override, message", [
    ({"air": {"supply_pressure": "7 m"}}, r"air\.supply_pressure: unit 'm' is not a unit of Pa"),
    ({"air": {"supply_presure": 7e5}}, r"air\.supply_presure: unknown key"),
    ({"geometry": {"base_radius": -1.0}}, r"geometry\.base_radius = -1 m: must be > 0\.05 m"),
    ({"valve": {"null_voltage": float("nan")}}, r"valve\.null_voltage: must be finite"),
    ({"valve": {"null_voltage": 11.0}}, r"valve\.null_voltage = 11 V: must be <= 10 V"),
    ({"valve_plant": {"dead_zone": [0.6, 0.7]}}, r"valve_plant\.dead_zone: expected 3 values"),
    ({"friction_plant": {"model": "magic"}}, r"friction_plant\.model = 'magic': must be one of"),
    ({"friction_plant": {"static": [1.0, 25.0, 29.0]}}, r"friction_plant\.static\[0\]"),
    ({"cylinder": {"annulus_area": 4e-3}}, r"cylinder\.annulus_area .* must be < bore_area"),
    ({"simulation": {"substeps": 2.5}}, r"simulation\.substeps: expected an integer"),
    ({"sensors": {"position_noise": True}}, r"sensors\.position_noise: expected a number"),
    ({"loads": {"50kg": {"mass": 400.0}}}, r"loads\.50kg\.mass = 400 kg: must be <= 300 kg"),
    ({"nonsense": {}}, r"nonsense: unknown section"),
])
def test_bad_values_are_refused_with_the_field_named(override, message):
    with pytest.raises(ConfigError, match=message):
        load_platform_config(overrides=override)


def test_unknown_load_name_is_refused():
    with pytest.raises(ConfigError, match=r"loads\.90kg: unknown load"):
        load_platform_config().load("90kg")


def test_malformed_yaml_is_reported_with_its_path(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("air: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        read_yaml(bad)
    with pytest.raises(ConfigError, match="cannot read configuration"):
        read_yaml(tmp_path / "missing.yaml")
