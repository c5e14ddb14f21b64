"""Shape error sees what side lengths miss: a square sheared into a rhombus."""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.sim.metrics import formation_deviation, shape_error, summarize
from formation_mpc.world.formation import square_formation
from formation_mpc.world.path import spline_path


def _rhombus(side: float, angle: float) -> np.ndarray:
    # robots 0 front-left, 1 front-right, 2 rear-left, 3 rear-right; all sides = side
    rear_left = np.array([0.0, side])
    rear_right = np.array([0.0, 0.0])
    shift = side * np.array([np.cos(angle), np.sin(angle)])
    front_right = rear_right + shift
    front_left = rear_left + shift
    return np.array([front_left, front_right, rear_left, rear_right])


def test_rhombus_has_zero_side_deviation_but_a_shape_error() -> None:
    f = square_formation(0.5)
    angle = np.radians(60.0)
    pos = _rhombus(0.5, angle)[None]
    assert np.max(formation_deviation(pos, f)) == pytest.approx(0.0, abs=1e-12)
    err = shape_error(pos, f)[0]
    # interior angle phi between the sides 3->2 (along +y) and 3->1 (at `angle`);
    # the diagonals of a rhombus with side a and angle phi: 2a sin(phi/2) and 2a cos(phi/2)
    phi = np.pi / 2 - angle
    diag = sorted([2 * 0.5 * np.sin(phi / 2), 2 * 0.5 * np.cos(phi / 2)])
    expected_max = max(abs(d - 0.5 * np.sqrt(2)) for d in diag)
    assert np.max(err) == pytest.approx(expected_max, rel=1e-12)


def test_payload_margin() -> None:
    f = square_formation(0.5)
    line = spline_path(np.array([[0.0, 0.0], [10.0, 0.0]]))
    square = f.offsets[None] + np.array([5.0, 0.0])
    rhombus = _rhombus(0.5, np.radians(60.0))[None]
    positions = np.concatenate([square, square, rhombus])
    m = summarize(positions, f, line, payload_tolerance_m=0.1)
    assert m["shape_error_max_m"] > m["formation_deviation_max_m"]
    assert m["payload_margin_m"] == pytest.approx(0.1 - m["shape_error_max_m"])
    assert m["payload_margin_m"] < 0
