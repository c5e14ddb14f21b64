"""The reinforcement-learning environments: the libraries' own API checks, observation and reward
against direct computation, and outside controllers (a trivial one, a CVXPY MPC) driving a robot
inside a formation whose other robots run our MPC."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")

from formation_mpc.envs import FormationEnv, FormationParallelEnv  # noqa: E402
from formation_mpc.envs.observation import RewardWeights, observation_size  # noqa: E402
from formation_mpc.errors import InputError  # noqa: E402


def test_parallel_env_passes_pettingzoo_api_test():
    from pettingzoo.test import parallel_api_test

    env = FormationParallelEnv(strategy="dual", path="turn", duration_s=5.0)
    assert env.possible_agents == ["robot_0", "robot_1", "robot_2", "robot_3"]
    parallel_api_test(env, num_cycles=150)
    # some robots agents, the others on the MPC
    parallel_api_test(FormationParallelEnv(strategy="single", robots=[1, 3], duration_s=1.0), num_cycles=30)


def test_single_env_passes_gymnasium_check_env():
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # advice only: unbounded observations, physical action units
        check_env(FormationEnv(duration_s=2.0))
        made = gymnasium.make("formation_mpc/Formation-v0", duration_s=2.0, robot=3)
        check_env(made.unwrapped)
    assert made.unwrapped.robot == 3


def test_bad_robots_are_refused():
    with pytest.raises(InputError, match="robots"):
        FormationParallelEnv(robots=[4])
    with pytest.raises(InputError, match="robots"):
        FormationParallelEnv(robots=[1, 1])
    env = FormationEnv(duration_s=1.0)
    env.reset(seed=0)
    with pytest.raises(InputError, match="action of robot 2"):
        env.step(np.array([np.nan, 0.0]))


def test_observation_and_reward_against_direct_computation():
    straight = FormationParallelEnv(strategy="dual", path="straight", duration_s=1.0)
    observations, _ = straight.reset(seed=1)
    for agent, obs in observations.items():  # at the start: on the path, in formation, at rest
        assert obs.shape == (observation_size(4),) == straight.observation_space(agent).shape
        np.testing.assert_allclose(obs[[0, 1, 2, 4, 6, 7]], 0.0, atol=1e-6)
        np.testing.assert_allclose(obs[8:], 0.0, atol=1e-6)
    env = FormationParallelEnv(strategy="dual", path="curved", duration_s=2.0)
    env.reset(seed=1)
    scenario = env.episode.scenario
    rng = np.random.default_rng(0)
    for _ in range(8):
        actions = {a: rng.uniform([-1, -0.5], [2, 0.5]).astype(np.float32) for a in env.agents}
        before = env.episode.nearest.copy()
        observations, rewards, _, _, _ = env.step(actions)
    states, inputs, nearest = env.episode.states, env.episode.inputs, env.episode.nearest
    dt, radius = scenario.settings.mpc.dt, scenario.settings.robot.radius_m
    w = RewardWeights()
    for i in range(4):
        obs = observations[f"robot_{i}"]
        track = scenario.tracks[i]
        k = nearest[i]
        tangent = np.array([np.cos(track.path.yaw[k]), np.sin(track.path.yaw[k])])
        offset = states[i, :2] - track.path.points[k]
        lateral = tangent[0] * offset[1] - tangent[1] * offset[0]  # cross product: left positive
        assert obs[0] == pytest.approx(lateral, abs=1e-5)
        assert obs[2] == pytest.approx(states[i, 3], abs=1e-5)
        np.testing.assert_allclose(obs[6:8], inputs[i], atol=1e-5)
        # formation error of robot j in the centreline frame at robot i's sample
        psi = track.center_yaw[k]
        for m, j in enumerate(j for j in range(4) if j != i):
            gap = states[j, :2] - states[i, :2]
            rotated = np.array([[np.cos(psi), np.sin(psi)], [-np.sin(psi), np.cos(psi)]]) @ gap
            nominal = scenario.formation.offsets[j] - scenario.formation.offsets[i]
            np.testing.assert_allclose(obs[8 + 2 * m: 10 + 2 * m], rotated - nominal, atol=1e-5)
        # the reward, term by term
        sides = [(a, b) for a, b in scenario.formation.side_pairs if i in (a, b)]
        formation = sum((np.hypot(*(states[a, :2] - states[b, :2])) - 0.5) ** 2 for a, b in sides)
        progress = track.path.s[nearest[i]] - track.path.s[before[i]]
        touching = min(np.hypot(*(states[i, :2] - states[j, :2])) for j in range(4) if j != i) < 2 * radius
        expected = (progress - dt * (w.lateral * lateral**2 + w.formation * formation
                                     + w.input * float(inputs[i] @ inputs[i])) - w.contact_penalty * touching)
        assert rewards[f"robot_{i}"] == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_reset_with_a_seed_repeats_a_noisy_episode():
    env = FormationEnv(strategy="dual", duration_s=1.0, overrides=["noise.measurement_position_std=0.02"])
    runs = []
    for _ in range(2):
        observation, _ = env.reset(seed=11)
        trace = [observation]
        for _ in range(10):
            trace.append(env.step(np.array([1.0, 0.0]))[0])
        runs.append(np.array(trace))
    np.testing.assert_array_equal(runs[0], runs[1])
    env.reset(seed=12)
    other = np.array([env.step(np.array([1.0, 0.0]))[0] for _ in range(10)])
    assert not np.array_equal(other, runs[0][1:])


def _drive(env: FormationEnv, policy) -> tuple[dict, float]:
    """Run one episode with ``policy(observation) -> [a, omega]``; the last info and worst deviation."""
    observation, info = env.reset(seed=0)
    worst = 0.0
    while True:
        observation, _, terminated, truncated, info = env.step(policy(observation))
        worst = max(worst, info["formation_deviation_max_m"])
        if terminated or truncated:
            return info, worst


def test_a_trivial_controller_drives_a_robot_inside_the_formation(tmp_path):
    """Robot 2 (rear left, following robot 0 in the dual-leader graph) on a proportional law."""

    def proportional(obs: np.ndarray) -> np.ndarray:
        lateral, heading, v, v_ref, kappa = obs[:5]
        gap_to_leader = obs[8]  # along-track formation error of robot 0 seen from robot 2
        return np.array([5.0 * (v_ref - v) + 10.0 * gap_to_leader,
                         -3.0 * lateral - 3.0 * heading + v * kappa])

    env = FormationEnv(strategy="dual", path="straight", robot=2)
    info, worst = _drive(env, proportional)
    assert info["outcome"] == "goal"  # no contact on the way (that would end it as a collision)
    assert worst < 0.1  # measured 0.083 m; the all-MPC team keeps 0.000 m here
    assert info["t"] < 9.0  # the all-MPC team takes 7.45 s
    # the episode is a run: save it, read it back, view it
    from formation_mpc import RunResult

    env.episode.result().save(tmp_path / "episode")
    saved = RunResult.load(tmp_path / "episode")
    assert saved.metrics["outcome"] == "goal" and saved.log.steps == round(info["t"] / 0.05)
    assert saved.metrics["formation_deviation_max_m"] == pytest.approx(worst, abs=1e-9)


class CvxpyMpc:
    """CVXPY's model-predictive-control example (a linear system, quadratic cost, bounded inputs),
    on the robot's error dynamics linearized about its reference speed.

    State ``[e_lat, e_heading, v - v_ref, f]`` with ``f`` the along-track formation error to the
    leader; input ``[a, omega - v_ref kappa]``; ``f`` shrinks as the robot goes faster than its
    leader (taken at ``v_ref``).
    """

    def __init__(self, dt: float, a_max: float, omega_max: float, horizon: int = 10) -> None:
        import cvxpy as cp

        self.dt, self.omega_max = dt, omega_max
        self.x0 = cp.Parameter(4)
        self.v_ref = cp.Parameter(nonneg=True)
        self.kappa_term = cp.Parameter()
        x = cp.Variable((4, horizon + 1))
        u = cp.Variable((2, horizon))
        q = np.array([20.0, 2.0, 1.0, 50.0])
        cost, constraints = 0, [x[:, 0] == self.x0]
        for t in range(horizon):
            constraints += [
                x[0, t + 1] == x[0, t] + dt * self.v_ref * x[1, t],
                x[1, t + 1] == x[1, t] + dt * u[1, t],
                x[2, t + 1] == x[2, t] + dt * u[0, t],
                x[3, t + 1] == x[3, t] - dt * x[2, t],
                cp.abs(u[0, t]) <= a_max,
                cp.abs(u[1, t] + self.kappa_term) <= omega_max,
            ]
            cost += cp.sum(cp.multiply(q, cp.square(x[:, t + 1]))) + 0.1 * cp.sum_squares(u[:, t])
        self.u = u
        self.problem = cp.Problem(cp.Minimize(cost), constraints)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        lateral, heading, v, v_ref, kappa = (float(c) for c in obs[:5])
        self.x0.value = np.array([lateral, heading, v - v_ref, float(obs[8])])
        self.v_ref.value = max(v_ref, 0.0)
        self.kappa_term.value = v_ref * kappa
        self.problem.solve()
        a, turn = self.u.value[:, 0]
        return np.array([a, turn + v_ref * kappa])


def test_a_cvxpy_mpc_drives_a_robot_inside_the_formation():
    pytest.importorskip("cvxpy")
    env = FormationEnv(strategy="dual", path="straight", robot=2)
    lim = env.episode.scenario.settings.limits
    mpc = CvxpyMpc(env.episode.scenario.settings.mpc.dt, lim.a_max, lim.omega_max)
    info, worst = _drive(env, mpc)
    assert mpc.problem.status == "optimal"
    assert info["outcome"] == "goal"
    assert worst < 0.08  # measured 0.049 m (the proportional law: 0.083 m)
