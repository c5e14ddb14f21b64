"""docs/extending.md's worked example, run: a toy stage term registered, in the QP, as its closed form says.

The term's module is the page's code block, saved to a file and imported; it
is registered the way the page says (one more entry in ``STAGE_TERMS``). The
compiled builder takes the registry when it is compiled, so with the toy term
it runs here as Python (``py_func``) over the compiled writers; nothing is
compiled while the registry is patched.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest

from formation_mpc.control import terms
from formation_mpc.control import terms_kernel as tk
from formation_mpc.control.fidelity_terms import core_supports_terms
from formation_mpc.control.layout import offsets, term_rows
from formation_mpc.qp.dense import DenseBackend
from formation_mpc.qp.problem import Bounds, MpcProblem
from formation_mpc.qp.reference import ReferenceBackend
from formation_mpc.settings.schema import resolve_settings
from formation_mpc.sim.simulation import Simulation
from formation_mpc.world.scenarios import build_scenario
from problem_factory import unicycle_jacobians

PAGE = Path(__file__).resolve().parents[1] / "docs" / "extending.md"


@pytest.fixture
def standstill(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):  # noqa: ANN201 - the example's module
    """The worked example's module, registered after the built-in terms."""
    text = PAGE.read_text()
    example = text[text.index("## Worked example"):]
    code = re.search(r"```python\n(.*?)```", example, re.S).group(1)
    path = tmp_path / "standstill_example.py"
    path.write_text(code)
    spec = importlib.util.spec_from_file_location("standstill_example", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.setattr(terms, "STAGE_TERMS", (*terms.STAGE_TERMS, module.TERM))
    return module


def test_the_registered_term_takes_rows_after_the_velocity_row(standstill) -> None:  # noqa: ANN001
    settings = resolve_settings("dual")
    rows = offsets(settings)
    assert rows["standstill"] == rows["velocity"] + 1 == 6
    assert rows["formation"] == 7 and term_rows(2, settings) == 13
    assert not core_supports_terms(settings)  # the team step sizes the default layout: robot by robot


def test_the_robots_terms_hold_the_rows_readable_and_compiled(standstill, monkeypatch) -> None:  # noqa: ANN001
    monkeypatch.setattr(tk, "STAGE_TERMS", terms.STAGE_TERMS)
    monkeypatch.setattr(tk, "STAGE_WRITERS", tuple(tk.njit(t.write) for t in terms.STAGE_TERMS))
    monkeypatch.setattr(tk, "_stage_term_rows", getattr(tk._stage_term_rows, "py_func", tk._stage_term_rows))
    sim = Simulation(build_scenario(resolve_settings("dual"), "straight"), duration_s=1.0)
    team = sim.team
    team._fill_terms = getattr(tk.fill_terms, "py_func", tk.fill_terms)
    team.measured[:, 3] = 0.7
    for i in team.graph.solve_order:
        start = int(team.nearest[i])
        fast, fast_ref, fast_idx = team._robot_terms_compiled(i)
        team.nearest[i] = start
        readable, ref, idx = team.robot_terms_reference(i)
        assert readable.rows.shape[1] == term_rows(len(team.couplings_of(i)), team.settings)
        np.testing.assert_array_equal(readable.rows[:, 6, :], np.tile([0.0, 0.0, 0.0, 1.0], (5, 1)))
        np.testing.assert_array_equal(readable.targets[:, 6], 0.0)
        np.testing.assert_array_equal(readable.weights[:, 6], standstill.WEIGHT)
        np.testing.assert_array_equal(fast_idx, idx)
        np.testing.assert_allclose(fast_ref, ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.rows, readable.rows, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.targets, readable.targets, rtol=0, atol=1e-10)
        np.testing.assert_array_equal(fast.weights, readable.weights)
        team.shared.indices[i] = idx
    log = sim.run()  # the run plans with the term, robot by robot
    assert sim.team.core is None and log.steps > 0


@pytest.mark.parametrize("backend", [ReferenceBackend, DenseBackend])
def test_one_step_qp_with_the_term_is_its_closed_form(standstill, backend) -> None:  # noqa: ANN001
    dt, v0, r_a, rd_a = 0.05, 1.2, 0.1, 0.3
    w = standstill.WEIGHT
    A, B = unicycle_jacobians(0.0, v0, dt)
    x0 = np.array([0.0, 0.0, 0.0, v0])
    reference = np.array([[v0 * dt, 0.0, 0.0, v0]])

    def solve(weight: float) -> np.ndarray:
        problem = MpcProblem(
            x0=x0, A=A[None], B=B[None], C=np.zeros((1, 4)),
            state_terms=standstill.readable(reference, np.zeros(1), weight),
            r=np.array([r_a, 0.1]), rd=np.array([rd_a, 0.1]), u_prev=np.zeros(2),
            bounds=Bounds(a_max=50.0, omega_max=2.0, v_min=-5.0, v_max=5.0, domega_step_max=1.0),
        )
        solution = backend().solve(problem)
        assert solution.u is not None
        return solution.u[0]

    a, omega = solve(w)
    assert a == pytest.approx(-(w * dt * v0) / (w * dt**2 + r_a + rd_a), rel=1e-9, abs=1e-12)
    assert omega == pytest.approx(0.0, abs=1e-12)
    assert solve(0.0)[0] == pytest.approx(0.0, abs=1e-12)
