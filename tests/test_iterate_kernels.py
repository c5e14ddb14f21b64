"""The backend's compiled iteration loop equals the controller's loop over MpcProblems."""

from __future__ import annotations

import copy

import numpy as np

from formation_mpc.control.controller import RobotController
from formation_mpc.qp.dense import DenseBackend
from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import build_scenario


def _states_and_terms():
    sim = Simulation(build_scenario(resolve_settings("dual", None, []), "turn"), duration_s=7.0)
    sim.run()
    sim.measured = sim.state.copy()
    return sim, [sim.robot_terms(i) for i in range(4)]


def test_iterate_equals_the_problem_loop() -> None:
    sim, terms = _states_and_terms()
    settings = sim.settings
    for i in range(4):
        fused = RobotController(settings, DenseBackend(fast=True))
        looped = RobotController(settings, DenseBackend(fast=True), keep_problems=True)
        fused.plan = copy.deepcopy(sim.controllers[i].plan)
        looped.plan = copy.deepcopy(sim.controllers[i].plan)
        a = fused.solve(sim.state[i], sim.u_prev[i], terms[i][0])
        b = looped.solve(sim.state[i], sim.u_prev[i], terms[i][0])
        assert a.iterations == b.iterations == len(looped.problems)
        np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.prediction, b.prediction, rtol=0, atol=1e-12)
        assert a.fallback is None and b.fallback is None


def test_iterate_counts_a_failed_qp_and_falls_back() -> None:
    sim, terms = _states_and_terms()
    settings = sim.settings
    controller = RobotController(settings, DenseBackend(fast=True))
    controller.plan = np.zeros((settings.mpc.horizon, 2))
    x0 = sim.state[0].copy()
    x0[3] = 10.0  # twice v_max: braking at a_max cannot bring it into the speed window in time
    result = controller.solve(x0, sim.u_prev[0], terms[0][0])
    assert result.iterations == 1 and result.qp_failures == 1
    assert result.fallback == "shifted"
