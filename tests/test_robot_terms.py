"""One robot's assembled cost (control/team.py, TeamPlanner.robot_terms_reference) against hand geometry.

The readable builder is the oracle of the compiled one, so it is checked here
on its own: the coupling targets of eqs. 16-18 (the other robot's prediction
plus the offset, relaxed by eqs. 20-21 with the signed curvature and turned
like the chord between the two robots' reference samples, i.e. the path
tangent midway between them), the heading unwrap of the coupling target, the
speed boost (IV-E) and path unlocking (IV-F) as they reach the reference.
Then the compiled builder is checked against it on settings drawn at random.

Row layout of a robot's terms: 4 tracking rows, 1 lateral, 1 velocity, then
3 rows (x or along, y or cross, heading) per coupling in ``couplings_of`` order.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formation_mpc.control.team import TeamPlanner
from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import build_scenario

RADIUS = 4.0


def arc_waypoints(sign: float) -> np.ndarray:
    """A circular arc of radius 4 m starting at the origin heading +x, turning left (+1) or right (-1)."""
    phi = np.linspace(0.0, 2.4, 25)
    return np.column_stack([RADIUS * np.sin(phi), sign * RADIUS * (1.0 - np.cos(phi))])


def make_sim(strategy: str, path, overrides: list[str] | None = None) -> TeamPlanner:
    """The team planner (control/team.py) of a fresh run: it holds the readable term builder."""
    return Simulation(build_scenario(resolve_settings(strategy, None, overrides or []), path)).team


def place(sim: TeamPlanner, robot: int, sample: int, heading_turns: int = 0) -> None:
    """Put ``robot`` on sample ``sample`` of its own path, heading along it, at 1 m/s."""
    path = sim.scenario.tracks[robot].path
    sim.measured[robot] = (path.x[sample], path.y[sample], path.yaw[sample] + 2 * np.pi * heading_turns, 1.0)
    sim.nearest[robot] = sample


def coupling_rows(sim: TeamPlanner, robot: int, other: int) -> slice:
    order = [c.other for c in sim.couplings_of(robot)]
    start = 6 + 3 * order.index(other)
    return slice(start, start + 3)


@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["left-turn", "right-turn"])
@pytest.mark.parametrize(("robot", "sample", "ahead"), [(2, 60, 10), (1, 60, 6), (3, 70, 8)])
def test_coupling_target_is_the_prediction_plus_the_relaxed_offset_along_the_chord_eqs16_20_21(
    sign: float, robot: int, sample: int, ahead: int
) -> None:
    """Single leader on a circle of radius R: robot ``robot`` couples to robot 0 (eq. 16).

    The offset is relaxed with kappa = sign / R (eqs. 20-21, left turns positive) and turned
    into the direction of the chord from robot's reference sample to robot 0's, which on a
    circle is the tangent midway between them.
    """
    sim = make_sim("single", arc_waypoints(sign))
    st_ = sim.settings.formation
    place(sim, robot, sample)
    rng = np.random.default_rng(robot)
    prediction = rng.normal(size=(6, 4))
    prediction[:, 2] = 0.1 * prediction[:, 2] + sim.measured[robot, 2]  # headings near the robot's
    sim.shared.predictions[0] = prediction
    sim.shared.indices[0] = sample + 30  # far ahead: path unlocking does not bind
    _, _, idx = sim.robot_terms_reference(robot)
    # the leader's samples an even number ahead, so the midpoint is a whole sample
    sim.shared.indices[0] = idx + ahead
    terms, _, idx2 = sim.robot_terms_reference(robot)
    np.testing.assert_array_equal(idx2, idx)
    center = sim.scenario.centerline
    rows = coupling_rows(sim, robot, 0)
    rel = sim.scenario.formation.offsets[robot] - sim.scenario.formation.offsets[0]
    kappa = sign / RADIUS
    along, lateral = rel[0] * (1 + kappa * st_.relax_sx), rel[1] * (1 + kappa * st_.relax_sy)
    for k in range(idx.size):
        a, b = idx[k], idx[k] + ahead
        chord = np.arctan2(center.y[b] - center.y[a], center.x[b] - center.x[a])
        t = np.array([np.cos(chord), np.sin(chord)])
        n = np.array([-np.sin(chord), np.cos(chord)])
        expected = prediction[k + 1, :2] + along * t + lateral * n
        # global frame: identity rows, the target is the point itself
        np.testing.assert_allclose(terms.rows[k, rows][:2, :2], np.eye(2), atol=0)
        np.testing.assert_allclose(terms.targets[k, rows][:2], expected, rtol=0, atol=1e-3)
        assert terms.targets[k, rows][2] == pytest.approx(prediction[k + 1, 2], abs=1e-12)
    np.testing.assert_allclose(terms.weights[:, rows], [[1000.0, 3000.0, 500.0]] * idx.size)


def test_coupling_heading_target_is_unwrapped_within_pi_of_the_robot() -> None:
    """Eq. 16's heading term: the leader's predicted heading shifted by the 2 pi multiple nearest
    the follower's own heading, so a robot whose heading reads 2 pi more is not told to spin."""
    for turns in (1, -1, 2):
        sim = make_sim("single", "straight")
        place(sim, 1, 30, heading_turns=turns)
        theta = np.array([0.0, 0.1, 0.2, -0.1, 0.05, 0.3])
        sim.shared.predictions[0][:, 2] = theta
        terms, ref, _ = sim.robot_terms_reference(1)
        rows = coupling_rows(sim, 1, 0)
        np.testing.assert_allclose(terms.targets[:, rows][:, 2], theta[1:] + 2 * np.pi * turns, atol=1e-12)
        np.testing.assert_allclose(ref[:, 2], 2 * np.pi * turns, atol=1e-12)


def test_straight_path_targets_single_leader_eq16() -> None:
    """Straight path along +x (yaw 0, kappa 0): target = leader's prediction + (d_along, d_lateral)."""
    sim = make_sim("single", "straight")
    prediction = np.random.default_rng(3).normal(size=(6, 4))
    sim.shared.predictions[0] = prediction
    for robot, offset in ((1, (0.0, -0.5)), (2, (-0.5, 0.0)), (3, (-0.5, -0.5))):
        place(sim, robot, 40)
        sim.shared.indices[0] = np.arange(45, 50)
        terms, _, _ = sim.robot_terms_reference(robot)
        rows = coupling_rows(sim, robot, 0)
        np.testing.assert_allclose(terms.targets[:, rows][:, :2], prediction[1:, :2] + offset, atol=1e-12)
        np.testing.assert_allclose(terms.targets[:, rows][:, 2], prediction[1:, 2], atol=1e-12)
    assert sim.robot_terms_reference(0)[0].targets.shape[1] == 6  # the leader has no formation term


def test_straight_path_targets_dual_leader_eqs17_18() -> None:
    """Eq. 17: robot 2 -> robot 0 + (-0.5, 0) with (8000, 3000, 0); eq. 18: robot 0 -> y_1 + 0.5, w_x = 0."""
    sim = make_sim("dual", "straight")
    rng = np.random.default_rng(4)
    for other in range(4):
        sim.shared.predictions[other] = rng.normal(size=(6, 4))
        sim.shared.indices[other] = np.arange(40, 45)
    place(sim, 2, 35)
    terms, _, _ = sim.robot_terms_reference(2)
    assert [c.other for c in sim.couplings_of(2)] == [0]
    leader = sim.shared.predictions[0][1:, :2]
    np.testing.assert_allclose(terms.targets[:, 6:8], leader + (-0.5, 0.0), atol=1e-12)
    np.testing.assert_allclose(terms.weights[:, 6:9], [[8000.0, 3000.0, 0.0]] * 5)
    place(sim, 0, 40)
    terms, _, _ = sim.robot_terms_reference(0)
    assert [c.other for c in sim.couplings_of(0)] == [1]
    np.testing.assert_allclose(terms.targets[:, 7], sim.shared.predictions[1][1:, 1] + 0.5, atol=1e-12)
    np.testing.assert_allclose(terms.weights[:, 6:9], [[0.0, 3000.0, 0.0]] * 5)


def test_lateral_and_velocity_rows_follow_the_reference() -> None:
    """The lateral row is the path normal at each reference sample; the velocity row reads v."""
    sim = make_sim("single", arc_waypoints(1.0))
    place(sim, 0, 50)
    terms, ref, idx = sim.robot_terms_reference(0)
    center = sim.scenario.centerline
    for k in range(idx.size):
        a, b = idx[k] - 1, idx[k] + 1
        tangent = np.arctan2(center.y[b] - center.y[a], center.x[b] - center.x[a])
        np.testing.assert_allclose(terms.rows[k, 4, :2], [-np.sin(tangent), np.cos(tangent)], atol=1e-4)
        assert terms.targets[k, 4] == pytest.approx(terms.rows[k, 4, :2] @ ref[k, :2], abs=1e-12)
    np.testing.assert_allclose(terms.weights[:, 4], 300.0)
    np.testing.assert_allclose(terms.rows[:, 5], [[0, 0, 0, 1.0]] * 5)
    np.testing.assert_allclose(terms.targets[:, 5], ref[:, 3])
    np.testing.assert_allclose(terms.weights[:, 5], 5.0)


def test_speed_boost_reaches_the_reference_of_a_robot_behind_ie() -> None:
    """IV-E: robot 1 (beside robot 0) 0.4 m behind it gets 1.5 * 0.4 = 0.6 m/s more; ahead, none."""
    sim = make_sim("single", "straight")
    track = sim.scenario.tracks[1]
    place(sim, 0, 50)
    place(sim, 1, 46)
    _, ref, idx = sim.robot_terms_reference(1)
    np.testing.assert_allclose(ref[:, 3], track.speed[idx] + 0.6, atol=1e-9)
    place(sim, 1, 53)
    _, ref, idx = sim.robot_terms_reference(1)
    np.testing.assert_allclose(ref[:, 3], track.speed[idx], atol=0)
    # robot 2, half a metre behind robot 0 in the formation: its lag counts from that slot
    track2 = sim.scenario.tracks[2]
    sim.shared.indices[0] = np.arange(80, 85)  # far ahead: path unlocking does not bind
    place(sim, 2, 41)  # 0.4 m behind its slot 0.5 m behind robot 0 at sample 50
    _, ref, idx = sim.robot_terms_reference(2)
    np.testing.assert_allclose(ref[:, 3], track2.speed[idx] + 0.6, atol=1e-9)
    # the leader is never boosted
    place(sim, 0, 20)
    _, ref, idx = sim.robot_terms_reference(0)
    np.testing.assert_allclose(ref[:, 3], sim.scenario.tracks[0].speed[idx], atol=0)


def test_unlocking_holds_a_rear_robot_behind_its_leader_ivf() -> None:
    """IV-F: dual, robot 2 follows robot 0. On a straight (kappa = 0) its reference stays
    0.4 m = 4 samples behind robot 0's reference samples, whatever its own progress."""
    sim = make_sim("dual", "straight")
    sim.shared.indices[0] = np.arange(20, 25)
    place(sim, 2, 30)
    _, _, idx = sim.robot_terms_reference(2)
    np.testing.assert_array_equal(idx, [16, 17, 18, 19, 20])
    # a single-leader grid: robot 4 is two rows behind robot 0, so one row spacing (0.5 m) more
    grid = make_sim("single", "straight", ['formation.shape="grid:3x2:0.5"'])
    grid.shared.indices[0] = np.arange(50, 55)
    place(grid, 4, 60)
    np.testing.assert_array_equal(grid.robot_terms_reference(4)[2], [41, 42, 43, 44, 45])
    # a robot well behind is not held back: its own look-ahead (below the limit) decides
    place(sim, 2, 5)
    _, _, idx = sim.robot_terms_reference(2)
    assert np.all(idx < 16) and idx[0] >= 5


# ----------------------------------------------------------------- compiled twin, random settings
def run_both_builders(sim: Simulation) -> int:
    """Run ``sim``, building every robot's terms with the compiled and the readable builder and
    asserting they agree; returns the number of builds compared. The team plans robot by robot
    (``use_core = False``) so that every build goes through :meth:`TeamPlanner.robot_terms`."""
    team = sim.team
    assert team.fast_terms, "the compiled term builder is in use with numba and the dense backend"
    team.use_core = False
    compiled = team.robot_terms
    calls = 0

    def both(i: int):
        nonlocal calls
        start = int(team.nearest[i])
        fast_terms, fast_ref, fast_idx = compiled(i)
        fast_nearest = int(team.nearest[i])
        team.nearest[i] = start
        terms, ref, idx = team.robot_terms_reference(i)
        assert fast_nearest == int(team.nearest[i])
        np.testing.assert_array_equal(fast_idx, idx)
        np.testing.assert_allclose(fast_ref, ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast_terms.rows, terms.rows, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast_terms.targets, terms.targets, rtol=0, atol=1e-10)
        np.testing.assert_array_equal(fast_terms.weights, terms.weights)
        none = np.zeros(terms.targets.shape)  # no dead-band: half-width 0 on every row
        np.testing.assert_array_equal(none if fast_terms.deadband is None else fast_terms.deadband,
                                      none if terms.deadband is None else terms.deadband)
        calls += 1
        return fast_terms, fast_ref, fast_idx

    team.robot_terms = both
    planned = 0  # steps at which the team planned (a braking team does not)
    while not sim.done:
        planned += not sim.braking
        sim.step()
    assert calls == planned * sim.scenario.formation.size, (calls, planned)
    return calls


@pytest.mark.parametrize("strategy", ["single", "dual"])
def test_compiled_terms_equal_the_readable_when_headings_read_whole_turns_more(strategy: str) -> None:
    """Both builders unwrap the reference and the coupling headings: robots whose heading reads
    2 pi more (or less) than their neighbours' get the same terms from both."""
    sim = Simulation(build_scenario(resolve_settings(strategy, None, []), arc_waypoints(1.0)), duration_s=1.0)
    sim.state[:, 2] += 2 * np.pi * np.array([1.0, 0.0, -1.0, 2.0])
    assert run_both_builders(sim) == 20 * 4



SETTINGS_DRAWS = st.fixed_dictionaries({
    "strategy": st.sampled_from(["single", "dual", "hybrid", "dual-full"]),
    "path": st.sampled_from(["curved", "turn-left", "turn-right"]),
    "qf_scale": st.lists(st.floats(0.05, 20.0), min_size=4, max_size=4),
    "sx": st.floats(-0.8, 0.8),
    "sy": st.floats(-0.8, 0.8),
    "boost_gain": st.floats(0.0, 4.0),
    "boost_cap": st.floats(0.0, 2.0),
    "unlock_gap": st.floats(0.0, 1.0),
    "unlock_gain": st.floats(0.0, 1.0),
    "frame": st.sampled_from(["global", "path"]),
    "lookahead": st.sampled_from(["reference", "measured"]),
    "max_samples": st.integers(1, 12),
    "shape": st.sampled_from(["square", "grid:3x2:0.5"]),
    "lateral": st.floats(0.0, 1000.0),
    "velocity": st.floats(0.0, 50.0),
})


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(SETTINGS_DRAWS)
def test_compiled_terms_equal_the_readable_on_random_settings(d: dict) -> None:
    """qf != q, other relaxation, boost and unlock gains, both frames, every strategy, two shapes."""
    q = (500.0, 400.0, 20.0, 1.0)
    qf = tuple(float(a * b) for a, b in zip(q, d["qf_scale"], strict=True))
    overrides = [
        f"weights.q={list(q)}", f"weights.qf={list(qf)}",
        f"weights.lateral={d['lateral']}", f"weights.velocity={d['velocity']}",
        f"formation.relax_sx={d['sx']}", f"formation.relax_sy={d['sy']}",
        f"strategy.boost_gain={d['boost_gain']}", f"strategy.boost_cap={d['boost_cap']}",
        f"strategy.unlock_gap_m={d['unlock_gap']}", f"strategy.unlock_curvature_gain={d['unlock_gain']}",
        f'strategy.formation_frame="{d["frame"]}"', f'strategy.lookahead_speed="{d["lookahead"]}"',
        f"strategy.lookahead_max_samples={d['max_samples']}", f'formation.shape="{d["shape"]}"',
    ]
    path = {"curved": "curved", "turn-left": arc_waypoints(1.0), "turn-right": arc_waypoints(-1.0)}[d["path"]]
    sim = Simulation(build_scenario(resolve_settings(d["strategy"], None, overrides), path), duration_s=1.5)
    # every robot at every planned step: 30 steps, fewer when a formation break brakes the team
    # (e.g. dual on grid:3x2 with weak relaxation plans 27 steps)
    assert run_both_builders(sim) >= sim.scenario.formation.size
