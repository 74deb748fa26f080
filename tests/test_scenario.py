"""Scenario validation, presets, TOML loading and per-episode randomisation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from subsearch_env.scenario import Scenario, list_scenarios, load_scenario

# One bad value per field; the error must name the field.
BAD_VALUES = {
    "name": 3,
    "description": None,
    "grid_shape": (0, 32),
    "cell_size_m": -5.0,
    "t0_s": 0.0,
    "step_s": float("nan"),
    "horizon_steps": 0,
    "drift_dt_s": 1e9,
    "mass_kg": -1.0,
    "mass_excess": 0.9,
    "volume_m3": 0.0,
    "drag_coefficient": -1.0,
    "frontal_area_m2": float("inf"),
    "added_mass_coefficient": -0.1,
    "initial_position_m": (4000.0, 3000.0, 10.0),
    "initial_velocity_ms": (0.0, 0.0, 99.0),
    "mean_current_ms": (0.0, "fast"),
    "perturbation_speed_ms": (0.3, 0.05),
    "perturbation_correlation_s": -1.0,
    "diffusivity_m2s": -0.5,
    "profile": "atlantis",
    "latitude_deg": 91.0,
    "longitude_deg": -200.0,
    "seabed_depth_m": 20_000.0,
    "current_file": "/no/such/dir/currents.nc",
    "loss_of_contact_time": "yesterday at noon",
    "bathymetry_file": 42,
    "profile_file": "/no/such/dir/profile.csv",
    "n_particles": 0,
    "belief_mode": "kalman",
    "poisson_mp": 0.0,
    "resample_threshold": 1.5,
    "resample_jitter": 1.0,
    "poisson_form": "gaussian",
    "grid_placement": "everywhere",
    "detection_model": "psychic",
    "equipment": ("no-such-sonar",),
    "detection_reward": -1.0,
    "detection_decay": 1.5,
    "cost_weight": -1.0,
    "randomize": "yes",
    "random_position_radius_m": -1.0,
    "random_current_speed_ms": (0.2, 0.1),
    "random_initial_speed_ms": (-1.0, 0.1),
    "random_mass_excess": (0.0, 0.8),
    "random_sonar_distance_m": (5.0, 1.0),
    "sonar_start_m": (-1.0, 10.0),
}


def test_every_field_has_a_bad_value_case():
    assert set(BAD_VALUES) == {f.name for f in dataclasses.fields(Scenario)}


@pytest.mark.parametrize("field_name", sorted(BAD_VALUES))
def test_bad_value_raises_value_error_naming_field(field_name):
    with pytest.raises(ValueError, match=field_name):
        Scenario(**{field_name: BAD_VALUES[field_name]})


def test_range_message_names_value_and_range():
    with pytest.raises(ValueError) as info:
        Scenario(cell_size_m=-5.0)
    msg = str(info.value)
    assert "cell_size_m=-5.0" in msg and "allowed range" in msg and "1000000.0" in msg


def test_initial_position_must_be_on_the_grid():
    with pytest.raises(ValueError, match=r"initial_position_m\[0\]"):
        Scenario(grid_shape=(10, 10), cell_size_m=100.0, initial_position_m=(1500.0, 10.0, -5.0))


def test_rescue_equipment_cannot_search():
    with pytest.raises(ValueError, match="cannot search"):
        Scenario(equipment=("divers",))


def test_presets_listed_and_loadable():
    names = list_scenarios()
    for required in ("paper-neutral", "paper-drift", "paper-sinking", "benchmark"):
        assert required in names
    for name in names:
        assert load_scenario(name).name == name


def test_paper_presets_carry_the_paper_numbers():
    s = load_scenario("paper-neutral")
    assert s.t0_s == 20 * 60 and s.step_s == 30 * 60 and s.horizon_steps == 10
    assert s.poisson_mp == 0.2 and s.n_particles == 1000
    assert s.perturbation_speed_ms == (0.05, 0.30)
    assert s.initial_position_m == (7200.0, 7200.0, -1000.0)  # paper [4, 3, -1] km, shifted
    assert load_scenario("paper-drift").initial_velocity_ms == (0.1, 0.2, 0.0)
    assert load_scenario("paper-sinking").initial_velocity_ms == (-0.1, -0.2, -0.3)


def test_overrides_and_unknown_override():
    s = load_scenario("paper-drift", n_particles=50, grid_shape=[64, 64])
    assert s.n_particles == 50 and s.grid_shape == (64, 64)
    with pytest.raises(ValueError, match="n_particle"):
        load_scenario("paper-drift", n_particle=50)
    with pytest.raises(ValueError, match="not a preset"):
        load_scenario("paper-nope")


def test_toml_round_trip_with_base(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('base = "paper-sinking"\nname = "mine"\nseabed_depth_m = 2500.0\n')
    s = load_scenario(path)
    assert s.name == "mine" and s.seabed_depth_m == 2500.0
    assert s.initial_velocity_ms == load_scenario("paper-sinking").initial_velocity_ms
    assert load_scenario(str(path), n_particles=7).n_particles == 7


def test_malformed_toml_names_file_and_problem(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("cell_size_m = = 3\n")
    with pytest.raises(ValueError, match="broken.toml.*malformed TOML"):
        load_scenario(path)


def test_toml_unknown_key_and_bad_value_name_the_file(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text("cel_size_m = 300.0\n")
    with pytest.raises(ValueError, match="typo.toml.*cel_size_m"):
        load_scenario(path)
    path.write_text("cell_size_m = -1.0\n")
    with pytest.raises(ValueError, match="typo.toml.*cell_size_m"):
        load_scenario(path)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        load_scenario(tmp_path / "absent.toml")


def test_sample_episode_stays_in_ranges_and_is_seeded():
    base = load_scenario("benchmark")
    a = base.sample_episode(np.random.default_rng(1))
    b = base.sample_episode(np.random.default_rng(1))
    c = base.sample_episode(np.random.default_rng(2))
    assert a == b and a != c and not a.randomize
    for s in (base.sample_episode(np.random.default_rng(k)) for k in range(200)):
        dx = np.subtract(s.initial_position_m[:2], base.initial_position_m[:2])
        assert np.hypot(*dx) <= base.random_position_radius_m + 1e-9
        lo, hi = base.random_current_speed_ms
        assert lo - 1e-12 <= np.hypot(*s.mean_current_ms) <= hi + 1e-12
        lo, hi = base.random_initial_speed_ms
        assert lo - 1e-12 <= np.hypot(*s.initial_velocity_ms[:2]) <= hi + 1e-12
        lo, hi = base.random_mass_excess
        assert lo <= s.mass_excess <= hi and s.mass_kg is None


def test_sample_episode_is_identity_without_randomize():
    s = load_scenario("paper-drift")
    assert s.sample_episode(np.random.default_rng(0)) is s


def test_forecast_placement_needs_a_uniform_ocean():
    sample = load_scenario("ionian-sample")
    with pytest.raises(ValueError, match="grid_placement"):
        sample.replace(grid_placement="forecast")
