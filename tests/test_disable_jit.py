"""With numba's JIT off (``NUMBA_DISABLE_JIT=1``, as the mutation runs use) the package imports and runs.

The kernels then run as Python. DAQP's C functions, which compiled kernels call
by symbol name, are called through ctypes instead (numba's external functions
cannot be called from Python), so the struct check at import solves its QP and
a short run gives the compiled run's inputs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("numba")

RUN = dict(strategy="dual", path="straight", duration_s=0.3)

SCRIPT_TEMPLATE = """
import json, time
import numpy as np
import formation_mpc.core.daqp_c  # checks the struct layouts with a QP solved through ctypes
from formation_mpc.api import simulate
from formation_mpc.core.jit import jit_available

start = time.perf_counter()
log = simulate(**{run!r}).log
print(json.dumps({{
    "jit": jit_available(), "wall_s": time.perf_counter() - start, "outcome": str(log.outcome),
    "t": np.asarray(log.t).tolist(), "inputs": log.inputs.tolist(), "states": log.states.tolist(),
    "step_times_s": np.asarray(log.step_times_s).tolist(),
}}))
"""
SCRIPT = SCRIPT_TEMPLATE.format(run=RUN)
# horizon 20: QPs of 40 variables, solved through their least-distance form (core/ldp_kernel.py)
LONG_HORIZON = dict(strategy="dual", path="curved", duration_s=0.15, overrides=["mpc.horizon=20"])


def _interpreted_run(script: str = SCRIPT) -> dict:
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


@pytest.fixture(scope="module")
def interpreted() -> dict:
    return _interpreted_run()


def test_a_short_run_with_the_jit_off_gives_the_compiled_runs_inputs(interpreted: dict) -> None:
    from formation_mpc.api import simulate

    assert interpreted["jit"] is False  # the kernels really ran as Python
    assert interpreted["wall_s"] < 60.0
    inputs, states = np.array(interpreted["inputs"]), np.array(interpreted["states"])
    assert len(interpreted["t"]) >= 5 and inputs.shape[0] >= 5
    assert np.all(np.isfinite(inputs)) and np.all(np.isfinite(states))
    compiled = simulate(**RUN).log
    assert interpreted["outcome"] == str(compiled.outcome)
    np.testing.assert_allclose(np.array(interpreted["t"]), compiled.t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(inputs[0], compiled.inputs[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(inputs, compiled.inputs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(states, compiled.states, rtol=0, atol=1e-9)


def test_the_step_times_are_measured_with_the_jit_off(interpreted: dict) -> None:
    assert np.all(np.array(interpreted["step_times_s"]) > 0.0)


def test_the_least_distance_form_runs_with_the_jit_off_and_gives_the_compiled_inputs() -> None:
    import warnings

    from formation_mpc.api import simulate

    interpreted = _interpreted_run(SCRIPT_TEMPLATE.format(run=LONG_HORIZON))
    assert interpreted["jit"] is False
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the look-ahead's note on a long horizon
        compiled = simulate(**LONG_HORIZON).log
    inputs = np.array(interpreted["inputs"])
    assert inputs.shape == compiled.inputs.shape and inputs.shape[0] >= 3
    np.testing.assert_allclose(inputs, compiled.inputs, rtol=0, atol=1e-9)
