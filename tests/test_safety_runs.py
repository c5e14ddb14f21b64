"""Whole runs with bodies: no contact with the safety layer, contacts without it, faults end at rest."""

from __future__ import annotations

from itertools import combinations
from pathlib import Path

import numpy as np
import pytest

from formation_mpc.api import simulate
from formation_mpc.errors import InputError

STRATEGIES = ("single", "dual", "dual-full", "hybrid")
NOISE = [
    "noise.measurement_position_std=0.03",
    "noise.measurement_heading_std=0.03",
    "noise.actuation_std=0.06",
]


def min_centre_distance(states: np.ndarray) -> float:
    """Smallest centre-to-centre distance over every recorded state, the final one included (m)."""
    pairs = list(combinations(range(states.shape[1]), 2))
    i, j = np.array(pairs).T
    return float(np.min(np.linalg.norm(states[:, i, :2] - states[:, j, :2], axis=-1)))


@pytest.fixture(scope="module")
def unseen_path(tmp_path_factory) -> str:
    path = Path(tmp_path_factory.mktemp("paths")) / "unseen.csv"
    path.write_text("x,y\n0,0\n4,0\n8,1\n10,4\n10,8\n7,11\n3,12\n")
    return str(path)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_no_contact_in_noise_free_runs(strategy: str, unseen_path: str) -> None:
    for path in ("straight", "turn", "curved", "composite", unseen_path):
        r = simulate(strategy=strategy, path=path)
        assert min_centre_distance(r.log.states) >= 0.30, path
        assert r.metrics["contact_steps"] == 0 and r.metrics["min_clearance_m"] >= 0.0
        assert r.metrics["outcome"] != "collision"


def test_paper_scenarios_still_reach_their_goal() -> None:
    for strategy in ("single", "dual"):
        for path in ("straight", "turn", "curved"):
            assert simulate(strategy=strategy, path=path).metrics["outcome"] == "goal", (strategy, path)


def test_without_the_safety_layer_the_paper_dual_turn_touches_and_is_a_collision() -> None:
    off = simulate(strategy="dual", path="turn", overrides=["safety.filter=false", "safety.avoidance=false"])
    m = off.metrics
    assert m["contact_steps"] > 0 and m["min_clearance_m"] < 0
    assert m["outcome"] == "collision" and not m["reached_goal"] and not m["valid"]
    assert m["abort_reason"].startswith("robots ") and "touch at t = " in m["abort_reason"]
    assert "speeds" in m["abort_reason"]
    assert np.all(np.abs(off.log.states[-1, :, 3]) < 1e-3)  # braked to rest
    on = simulate(strategy="dual", path="turn").metrics
    assert on["contact_steps"] == 0 and on["outcome"] == "goal" and on["filter_interventions"] > 0
    assert m["goal_reached_s"] is None and m["time_to_goal_s"] is None  # braked before its goal
    # going on through the contact (the paper-scripts presets): still a collision, the goal time kept apart
    over = ["safety.filter=false", "safety.avoidance=false", "safety.stop_on_contact=false"]
    went_on = simulate(strategy="dual", path="turn", overrides=over).metrics
    assert went_on["outcome"] == "collision" and not went_on["reached_goal"] and not went_on["valid"]
    assert went_on["time_to_goal_s"] is None and went_on["contact_steps"] > 0
    assert went_on["goal_reached_s"] is not None and went_on["goal_reached_s"] > 9.0
    assert "touch at t = " in went_on["abort_reason"] and "the run went on" in went_on["abort_reason"]


@pytest.mark.parametrize("robot, t_stop", [(0, 6.0), (3, 3.0)])
def test_a_stopped_robot_ends_the_run_aborted_at_rest_without_contact(robot: int, t_stop: float) -> None:
    over = [f"faults.stop_robot={robot}", f"faults.stop_time_s={t_stop}"]
    r = simulate(strategy="single", path="straight", overrides=over)
    assert r.metrics["outcome"] == "aborted"
    assert r.metrics["contact_steps"] == 0 and min_centre_distance(r.log.states) >= 0.30
    assert np.all(np.abs(r.log.states[-1, :, 3]) < 1e-3)


def test_without_the_filter_a_stopped_front_robot_is_hit() -> None:
    over = ["faults.stop_robot=0", "faults.stop_time_s=6", "safety.filter=false"]
    m = simulate(strategy="single", path="straight", overrides=over).metrics
    assert m["contact_steps"] > 0 and m["outcome"] == "collision"


def test_a_braking_team_runs_to_rest_past_the_duration() -> None:
    over = ["faults.stop_robot=3", "faults.stop_time_s=4"]
    r = simulate(strategy="dual", path="turn", overrides=over, duration_s=4.5)
    assert r.metrics["outcome"] == "aborted"
    assert r.log.t[-1] > 4.5
    assert np.all(np.abs(r.log.states[-1, :, 3]) < 1e-3)


def test_noisy_run_touches_without_the_filter_and_not_with_it() -> None:
    off = simulate(strategy="dual", path="curved", overrides=[*NOISE, "safety.filter=false"], seed=0).metrics
    on = simulate(strategy="dual", path="curved", overrides=NOISE, seed=0).metrics
    assert off["contact_steps"] > 0
    assert on["contact_steps"] == 0 and on["min_clearance_m"] >= 0.0


def test_metrics_carry_clearance_contacts_validity_and_filter_fields() -> None:
    m = simulate(strategy="single", path="turn").metrics
    for key in (
        "min_clearance_m",
        "contact_steps",
        "valid",
        "speed_violations",
        "acceleration_violations",
        "yaw_rate_violations",
        "yaw_rate_change_violations",
        "solver_fallbacks",
        "filter_interventions",
        "filter_share",
        "filter_da_max_mps2",
        "filter_domega_max_radps",
        "filter_time_median_us",
    ):
        assert key in m
    assert m["valid"] is True
    assert m["min_clearance_m"] == pytest.approx(m["min_pair_distance_m"] - 0.30)


def test_sweep_rows_carry_the_safety_metrics() -> None:
    from formation_mpc.experiments.sweep import plan_sweep, run_task

    task = plan_sweep(["single"], ["straight"], runs=1, seed=1)[0]
    row = run_task(task)
    assert {"min_clearance_m", "contact_steps", "valid", "filter_interventions"} <= set(row)


def test_world_file_refuses_a_path_through_a_rack(tmp_path: Path) -> None:
    world = tmp_path / "w.toml"
    world.write_text('[[racks]]\nname = "rack C"\nx_min = 8.0\nx_max = 9.0\ny_min = 0.3\ny_max = 2.0\n')
    with pytest.raises(InputError, match=r"rack C .* blocks the path: robot 0's body .* s = 8\.\d\d m"):
        simulate(strategy="single", path="straight", world=world)


def test_world_bad_files_are_one_line_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[[racks]]\nx_min = 1.0\nx_max = 0.5\ny_min = 0\ny_max = 1\n")
    with pytest.raises(InputError, match=r"racks\[0\]: x_min = 1 must be below x_max = 0.5"):
        simulate(strategy="single", path="straight", world=bad)
    with pytest.raises(InputError, match="no such file"):
        simulate(strategy="single", path="straight", world=tmp_path / "none.toml")


def test_racks_beside_the_path_are_never_touched(tmp_path: Path) -> None:
    world = tmp_path / "aisle.toml"
    world.write_text(
        "[arena]\nx_min = -2.0\nx_max = 22.0\ny_min = -1.2\ny_max = 1.2\n"
        "[[racks]]\nx_min = 6.0\nx_max = 14.0\ny_min = 0.62\ny_max = 1.2\n"
    )
    r = simulate(strategy="dual", path="straight", world=world)
    left = r.log.states[:, [0, 2], :]
    inside = (left[..., 0] > 6.0 - 0.15) & (left[..., 0] < 14.0 + 0.15)
    assert np.all(left[..., 1][inside] <= 0.62 - 0.15 + 1e-9)
    assert r.metrics["outcome"] == "goal"


def test_formation_file_radii_are_bodies(tmp_path: Path) -> None:
    shape = tmp_path / "f.toml"
    shape.write_text(
        "offsets = [[0.25, 0.3], [0.25, -0.3], [-0.25, 0.3], [-0.25, -0.3]]\nradii = [0.2, 0.2, 0.1, 0.1]\n"
    )
    r = simulate(strategy="single", path="straight", overrides=[f'formation.shape="{shape}"'])
    np.testing.assert_allclose(r.log.radii, [0.2, 0.2, 0.1, 0.1])
    shape.write_text(
        "offsets = [[0.25, 0.3], [0.25, -0.3], [-0.25, 0.3], [-0.25, -0.3]]\nradii = [0.35, 0.3, 0.1, 0.1]\n"
    )
    with pytest.raises(InputError, match="robots 0 and 1 are 0.600 m apart"):
        simulate(strategy="single", path="straight", overrides=[f'formation.shape="{shape}"'])


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_no_contact_in_noise_free_grid_runs(strategy: str, unseen_path: str) -> None:
    for path in ("straight", "turn", "curved", "composite", unseen_path):
        r = simulate(strategy=strategy, path=path, overrides=['formation.shape="grid:3x2:0.5"'])
        assert min_centre_distance(r.log.states) >= 0.30, path


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize("horizon", [5, 10])
def test_no_contact_in_noisy_batches(strategy: str, horizon: int) -> None:
    for path in ("straight", "turn", "curved"):
        for seed in range(5):
            m = simulate(
                strategy=strategy, path=path, overrides=[*NOISE, f"mpc.horizon={horizon}"], seed=seed
            ).metrics
            assert m["contact_steps"] == 0, (path, seed)


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_no_contact_whichever_robot_stops_whenever(strategy: str) -> None:
    for path in ("straight", "turn", "curved", "composite"):
        for robot in range(4):
            for t_stop in (1.0, 4.0, 7.0):
                over = [f"faults.stop_robot={robot}", f"faults.stop_time_s={t_stop}"]
                r = simulate(strategy=strategy, path=path, overrides=over)
                assert r.metrics["contact_steps"] == 0, (path, robot, t_stop)
                assert r.metrics["outcome"] == "aborted", (path, robot, t_stop)
                assert np.all(np.abs(r.log.states[-1, :, 3]) < 1e-3)


def test_cli_world_refusal_is_one_line_and_writes_nothing(cli, tmp_path: Path) -> None:
    world = tmp_path / "w.toml"
    world.write_text('[[racks]]\nname = "rack C"\nx_min = 8.0\nx_max = 9.0\ny_min = 0.3\ny_max = 2.0\n')
    out = tmp_path / "run"
    code, _stdout, err = cli("run", "--path", "straight", "--world", str(world), "--out", str(out))
    assert code == 2
    assert err.startswith("error: ") and "rack C" in err and len(err.strip().splitlines()) == 1
    assert not (out / "metrics.json").exists()
    code, stdout, _err = cli(
        "run", "--path", "straight", "--duration", "1", "--world", str(world).replace("w.toml", "none.toml")
    )
    assert code == 2
