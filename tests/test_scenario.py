import dataclasses
import math
import re

import numpy as np
import pytest
from click.testing import CliRunner

from model.scenario import Scenario, ScenarioError, random_users, with_random_users
from model.scenario_file import load_scenario, save_scenario, scenario_to_toml
from uavmec.cli import main


def test_defaults_are_table_iii(scenario):
    s = scenario
    assert (s.max_speed_mps, s.max_tx_power_w, s.bandwidth_hz, s.task_bits) == (20, 0.1, 1e6, 1e8)
    assert (s.max_user_cpu_hz, s.max_uav_cpu_hz, s.slot_s) == (1e8, 2e10, 0.5)
    assert math.isclose(s.noise_at_uav_w, 1e-13) and math.isclose(s.noise_at_eve_w, 1e-13)
    assert (s.min_secrecy_rate_bps, s.user_cycles_per_bit, s.uav_cycles_per_bit) == (
        0.9e6,
        1000,
        1000,
    )
    assert (s.user_capacitance, s.uav_energy_budget_j) == (1e-28, 20000)
    assert (s.los_env_a, s.los_env_b, s.los_excess_loss_db, s.nlos_excess_loss_db) == (
        12.08,
        0.11,
        1.6,
        23.0,
    )
    assert (s.min_altitude_m, s.max_altitude_m) == (100, 150)
    assert s.jammer_xy_m == (300, 250) and s.uav_start_m == (0, 250, 100)
    assert s.eve_centre_xy_m == (290, 150) and s.eve_altitude_m == 100 and s.eve_radius_m == 25
    assert (
        s.offload_reward_per_bit,
        s.collision_penalty,
        s.uav_cpu_penalty,
        s.unfinished_penalty_per_bit,
    ) == (2.5e-7, 1, 10, 1e-7)
    assert s.num_users == 5 and s.energy_weight == 0.5 and s.delay_weight == 0.5


def test_every_field_documents_unit_and_source():
    for f in dataclasses.fields(Scenario):
        assert f.metadata["unit"] and f.metadata["doc"] and f.metadata["source"], f.name


def test_paper_layout_tells_fig5_story(scenario):
    users = scenario.users_xy
    to_jammer = np.hypot(*(users - scenario.jammer_xy).T)
    to_eve = np.hypot(*(users - scenario.eve_centre).T)
    assert np.argmin(to_jammer) == 1  # U2 nearest the jammer
    assert set(np.argsort(to_eve)[:2]) == {3, 4}  # U4 and U5 nearest the eavesdropper
    assert (to_eve > scenario.eve_radius_m).all()
    assert ((users >= 0) & (users <= 500)).all()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"max_tx_power_w": -0.1}, "'max_tx_power_w' = -0.1 is out of range; allowed: (0.0, inf)"),
        ({"jammer_power_w": -1.0}, "'jammer_power_w' = -1.0 is out of range; allowed: [0.0, inf)"),
        ({"eve_radius_m": -5.0}, "'eve_radius_m' = -5.0 is out of range; allowed: [0.0, inf) m"),
        ({"min_altitude_m": 160.0}, "'min_altitude_m' = 160.0 exceeds 'max_altitude_m' = 150.0"),
        ({"bandwidth_hz": float("nan")}, "'bandwidth_hz' = nan is not finite"),
        ({"slot_s": float("inf")}, "'slot_s' = inf is not finite"),
        ({"energy_weight": 1.5}, "'energy_weight' = 1.5 is out of range; allowed: [0.0, 1.0]"),
        ({"num_users": 2.5}, "'num_users' = 2.5 is not an integer"),
        ({"carrier_hz": "2 GHz"}, "'carrier_hz' = \"2 GHz\" is not a number"),  # as TOML writes it
        ({"num_users": 4}, "'users_xy_m' has 5 positions but 'num_users' = 4"),
        ({"users_xy_m": [[1.0, 2.0]] * 4 + [[600.0, 1.0]]}, "user 5 at [600.0, 1.0] lies outside"),
        ({"users_xy_m": [[1.0, 2.0, 3.0]] * 5}, "user 1 = [1.0, 2.0, 3.0] is not an [x, y] pair"),
        ({"uav_start_m": (0.0, 250.0, 90.0)}, "'uav_start_m' has altitude 90.0 m outside"),
        ({"uav_start_m": (-50.0, 250.0, 100.0)}, "[-50.0, 250.0, 100.0] lies outside the area"),
        ({"uav_start_m": (290.0, 150.0, 110.0)}, "closer than 'min_eve_distance_m' = 20.0 m"),
        ({"jammer_xy_m": (1.0, 2.0, 3.0)}, "'jammer_xy_m' = [1.0, 2.0, 3.0] must be a list of 2"),
    ],
)
def test_bad_scenarios_are_rejected_with_field_value_and_range(scenario, change, message):
    with pytest.raises(ScenarioError) as error:
        dataclasses.replace(scenario, **change)
    assert message in str(error.value)


def test_toml_round_trip(tmp_path, scenario):
    path = tmp_path / "scenario.toml"
    save_scenario(scenario, path)
    assert load_scenario(path) == scenario
    text = path.read_text()
    assert "noise_at_uav_dbm = -100.0" in text
    assert "# Peak transmit power P_k^max of a user. [W] Source: Table III." in text
    with pytest.raises(FileExistsError):
        save_scenario(scenario, path)


def test_partial_file_keeps_defaults_and_converts_dbm(tmp_path, scenario):
    path = tmp_path / "s.toml"
    path.write_text("[channel]\nnoise_at_eve_dbm = -90\n[security]\neve_radius_m = 40\n")
    loaded = load_scenario(path)
    assert math.isclose(loaded.noise_at_eve_w, 1e-12)
    assert loaded.eve_radius_m == 40.0
    assert loaded.task_bits == scenario.task_bits


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[channel]\nbandwith_hz = 1e6\n", "unknown key 'bandwith_hz' in [channel]"),
        ("[users]\nbandwidth_hz = 1e6\n", "(it belongs in [channel])"),
        ("[radio]\nx = 1\n", "unknown section [radio]"),
        ("[users]\nmax_tx_power_w = -1\n", "'max_tx_power_w' = -1.0 is out of range"),
        ("[channel]\nnoise_at_uav_dbm = nan\n", "'noise_at_uav_dbm' = nan must be a finite"),
        ("[uav]\nmin_altitude_m = 200\n", "'min_altitude_m' = 200.0 exceeds 'max_altitude_m'"),
        ("[security]\neve_radius_m = -3\n", "'eve_radius_m' = -3.0 is out of range"),
        ("[users]\nusers_xy_m = [[1, 2], [3, 4]]\n", "'users_xy_m' has 2 positions but"),
        ("[users\n", "not valid TOML"),
    ],
)
def test_bad_scenario_files_are_rejected(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    assert message in str(error.value)
    assert str(path) in str(error.value)


def test_random_layouts_are_seeded_and_outside_the_disk(scenario):
    first = with_random_users(scenario, 7)
    again = with_random_users(scenario, 7)
    other = with_random_users(scenario, 8)
    assert first == again and first != other
    many = random_users(scenario, np.random.default_rng(1), 2000)
    assert (np.hypot(*(many - scenario.eve_centre).T) > scenario.eve_radius_m).all()
    assert (many >= 0).all() and (many <= 500).all()
    bigger = with_random_users(scenario, 3, num_users=9)
    assert bigger.num_users == 9 and bigger.users_xy.shape == (9, 2)


def test_toml_lists_every_field(scenario):
    text = scenario_to_toml(scenario)
    for f in dataclasses.fields(Scenario):
        key = f.name.removesuffix("_w") + "_dbm" if f.metadata["file_unit"] else f.name
        assert f"\n{key} = " in text


def test_a_los_link_losing_more_than_a_nlos_one_is_refused(tmp_path, run):
    # eta_LoS > eta_NLoS would make the gain grow with distance: the disk's distance bounds
    # would bound nothing. Equality is the limit and allowed.
    with pytest.raises(ScenarioError) as refused:
        Scenario(los_excess_loss_db=23.5, nlos_excess_loss_db=23.0)
    message = str(refused.value)
    assert "'los_excess_loss_db' = 23.5" in message and "'nlos_excess_loss_db' = 23.0" in message
    assert "[0, 23.0] dB" in message
    Scenario(los_excess_loss_db=23.0, nlos_excess_loss_db=23.0)
    path = tmp_path / "swapped.toml"
    path.write_text("[channel]\nlos_excess_loss_db = 23.0\nnlos_excess_loss_db = 1.6\n")
    result = CliRunner().invoke(main, ["scenario", "show", "--scenario", str(path)])
    assert result.exit_code == 1, result.output  # the CLI's refusal, not a traceback
    assert "los_excess_loss_db" in result.output and "Traceback" not in result.output


def test_a_disk_that_is_a_point_on_the_jammer_is_refused():
    # E would sit on the jammer at altitude 0: an infinite jamming gain, which bounds nothing.
    with pytest.raises(ScenarioError, match=re.escape("'jammer_xy_m' = [300.0, 250.0]")):
        Scenario(eve_centre_xy_m=(300.0, 250.0), eve_radius_m=0.0, eve_altitude_m=0.0)
    Scenario(eve_centre_xy_m=(300.0, 250.0), eve_radius_m=1.0, eve_altitude_m=0.0)
