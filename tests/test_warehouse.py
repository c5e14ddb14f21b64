"""The warehouse preset holds the payload under 2 cm of noise."""

from __future__ import annotations

import pytest

from formation_mpc.api import simulate

NOISE = [
    "noise.measurement_position_std=0.02", "noise.measurement_heading_std=0.02", "noise.actuation_std=0.04",
]


@pytest.mark.parametrize("shape", ["square", "grid:3x2:0.5"])
def test_the_noisy_turn_reaches_the_goal_without_contact_within_the_payload_tolerance(shape):
    overrides = [*NOISE, f'formation.shape="{shape}"']
    m = simulate(preset="warehouse", path="turn", overrides=overrides, seed=11).metrics
    assert m["outcome"] == "goal"
    assert m["min_pair_distance_m"] >= 0.30  # bodies of 0.15 m never touch
    assert m["formation_deviation_max_m"] <= 0.15
    assert m["time_to_goal_s"] <= 1.15 * 10.10  # the paper's single leader without noise: 10.10 s


def test_the_papers_settings_fail_the_same_run():
    m = simulate(strategy="dual", path="turn", overrides=NOISE, seed=11).metrics
    assert m["outcome"] != "goal" or m["formation_deviation_max_m"] > 0.15


def test_run_takes_the_warehouse_preset(cli):
    code, out, err = cli("run", "--preset", "warehouse", "--path", "curved", "--duration", "2")
    assert code == 0, err
