"""Vehicle parameters: defaults of docs/architecture.md §4.3, provenance metadata, TOML/JSON, bad
input."""

from __future__ import annotations

import dataclasses
import math

import pytest

from solver.vehicle import FIELD_TABLE, Vehicle


def test_shinkansen_defaults_match_design_table():
    v = Vehicle.shinkansen()
    assert v.carbody_weight == 312e3 and v.truck_weight == 31e3 and v.wheelset_weight == 18e3
    assert v.total_weight == pytest.approx(446e3)
    assert v.static_wheel_load == pytest.approx(55.75e3)
    assert v.speed == pytest.approx(72.22, rel=1e-3)
    assert v.hertz_G == pytest.approx(5.2e-8, rel=0.01)
    assert v.flange_gap == 0.005 and v.derail_limit == 0.070
    assert 1.25 <= v.carbody_cg_height <= 1.45
    assert 0.020 <= v.lateral_stopper_gap <= 0.030


def test_every_field_has_unit_and_provenance():
    allowed = {"paper", "source", "est", "paper-derived"}
    for f in dataclasses.fields(Vehicle):
        assert f.metadata["unit"], f.name
        assert f.metadata["source"] in allowed, f.name
        assert f.metadata["doc"], f.name
    assert len(FIELD_TABLE) == len(dataclasses.fields(Vehicle))


@pytest.mark.parametrize("fmt", ["toml", "json"])
def test_round_trip_file_and_text(tmp_path, fmt):
    v = Vehicle.shinkansen().replace(carbody_cg_height=1.3, rail_tilt_k=3e7)
    path = tmp_path / f"car.{fmt}"
    text = getattr(v, f"to_{fmt}")(path)
    loader = getattr(Vehicle, f"from_{fmt}")
    assert loader(path) == v
    assert loader(str(path)) == v
    assert loader(text) == v


def test_partial_toml_with_vehicle_table_takes_defaults():
    v = Vehicle.from_toml("[vehicle]\ncarbody_cg_height = 1.4\n")
    assert v.carbody_cg_height == 1.4
    assert v.carbody_weight == Vehicle().carbody_weight


def test_unknown_key_is_rejected():
    with pytest.raises(ValueError, match="carbody_colour"):
        Vehicle.from_dict({"carbody_colour": 1.0})
    with pytest.raises(ValueError, match="not_a_field"):
        Vehicle().replace(not_a_field=1.0)


@pytest.mark.parametrize(
    "name, value",
    [
        ("carbody_weight", 0.0),
        ("truck_weight", -1.0),
        ("wheelset_Ix", 0.0),
        ("air_spring_kz", -5.0),
        ("axle_box_ky", 0.0),
        ("friction_coefficient", 0.0),
        ("friction_coefficient", -0.1),
        ("speed", math.nan),
        ("kalker_f22", math.inf),
        ("yaw_damper_c", -1.0),
    ],
)
def test_impossible_values_name_the_field(name, value):
    with pytest.raises(ValueError, match=name):
        Vehicle(**{name: value})


def test_gaps_at_or_beyond_the_derailment_limit_are_rejected():
    with pytest.raises(ValueError, match="flange_gap"):
        Vehicle(flange_gap=0.070)
    with pytest.raises(ValueError, match="flange_gap"):
        Vehicle(flange_gap=0.1)
    with pytest.raises(ValueError, match="lateral_stopper_gap"):
        Vehicle(lateral_stopper_gap=0.08)


def test_invalid_toml_and_json_raise_value_error():
    with pytest.raises(ValueError, match="TOML"):
        Vehicle.from_toml("carbody_weight = = 1\n")
    with pytest.raises(ValueError, match="JSON"):
        Vehicle.from_json("{ not json")
    with pytest.raises(ValueError, match="carbody_weight"):
        Vehicle.from_json('{"carbody_weight": "heavy"}')


def test_yaw_damper_may_be_switched_off():
    assert Vehicle(yaw_damper_c=0.0).yaw_damper_c == 0.0
