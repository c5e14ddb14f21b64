"""Monitor, validity, contacts and obstacle rows, each against a hand-made case."""

from __future__ import annotations

import numpy as np
import pytest

from formation_mpc.settings.schema import FaultSettings, LimitSettings
from formation_mpc.sim.contacts import contact_summary
from formation_mpc.sim.monitor import TeamMonitor
from formation_mpc.sim.validity import limit_violations, validity_summary
from formation_mpc.world.formation import square_formation
from formation_mpc.world.obstacles import World, obstacle_half_planes, rect_distance, world_from_dict

SQUARE = square_formation(0.5)
RADII = np.full(4, 0.15)
NOMINAL = np.array(
    [[0.25, 0.25, 0, 0], [0.25, -0.25, 0, 0], [-0.25, 0.25, 0, 0], [-0.25, -0.25, 0, 0]], float
)


def monitor(**faults) -> TeamMonitor:
    return TeamMonitor(SQUARE, RADII, FaultSettings(**faults), 0.05)


def test_monitor_is_quiet_in_formation() -> None:
    assert monitor().check(NOMINAL, 1.0) is None


def test_monitor_sees_contact_squeeze_and_a_stretched_diagonal() -> None:
    touching = NOMINAL.copy()
    touching[3, :2] = [0.2, 0.1]  # 0.158 m from robot 0: overlap
    event = monitor().check(touching, 2.0)
    assert event.outcome == "collision" and event.reason.startswith("robots 0-3 touch at t = 2.00 s")
    squeezed = NOMINAL.copy()
    squeezed[2, :2] = [-0.06, 0.25]  # 0.31 m behind robot 0: 0.01 m clearance
    event = monitor().check(squeezed, 2.0)
    assert event.outcome == "aborted" and event.reason.startswith("squeeze: robots 0-2 0.010 m")
    stretched = NOMINAL.copy()
    stretched[3, :2] = [-1.25, -1.25]  # the 0-3 diagonal: 2.12 m for 0.71 m; sides 1-3 and 2-3 less
    event = monitor(break_tolerance_m=1.2).check(stretched, 3.0)
    assert event.outcome == "aborted" and event.reason.startswith("formation break: robots 0-3")


def test_monitor_flags_a_robot_slower_than_it_predicted_and_ignores_noise_on_the_speed() -> None:
    m = monitor()
    rng = np.random.default_rng(0)
    state = NOMINAL.copy()
    state[:, 3] = 3.0
    for _ in range(40):  # measured speed noise of 0.05 m/s: no fault
        measured = state + np.column_stack([np.zeros((4, 3)), rng.normal(0, 0.05, 4)])
        m.observe(measured)
        assert m.check(state, 1.0) is None
        m.expect(measured, np.zeros((4, 2)))
    # robot 1 now loses 0.25 m/s a step without planning to
    flagged_after = None
    for steps in range(1, 4):
        state[1, 3] -= 0.25
        m.observe(state)
        event = m.check(state, 2.0)
        if event is not None:
            flagged_after = steps
            break
        m.expect(state, np.zeros((4, 2)))
    assert event is not None and event.reason.startswith("fault: robot 1 lost")
    assert flagged_after is not None and flagged_after <= 2  # within two steps (0.10 s)


def test_limit_violations_are_counted_from_the_log() -> None:
    lim = LimitSettings()
    states = np.zeros((4, 2, 4))
    states[2, 1, 3] = lim.v_max + 0.1
    inputs = np.zeros((3, 2, 2))
    inputs[0, 0, 0] = lim.a_max + 0.5
    inputs[1, 0, 1] = lim.omega_max + 0.1  # also a yaw-rate jump from 0
    found = limit_violations(states, inputs, lim, 0.05)
    assert found == {
        "speed_violations": 1,
        "acceleration_violations": 1,
        "yaw_rate_violations": 1,
        "yaw_rate_change_violations": 2,  # up at step 1, back down at step 2
    }
    assert validity_summary(0, found, 0)["valid"] is False
    assert validity_summary(0, dict.fromkeys(found, 0), 0)["valid"] is True


def test_contact_summary_counts_every_recorded_state_the_final_one_included() -> None:
    states = np.zeros((3, 2, 4))
    states[:, 1, 0] = [1.0, 0.5, 0.29]
    summary = contact_summary(states, np.full(2, 0.15), np.array([0.0, 0.05, 0.1]))
    assert summary["contact_steps"] == 1
    assert summary["min_clearance_m"] == pytest.approx(-0.01)
    assert summary["first_contact"].startswith("robots 0-1 touch at t = 0.10 s (overlap 0.010 m")


def test_obstacle_half_planes_keep_their_points_clear() -> None:
    world = World(
        racks=np.array([[1.0, 1.0, 2.0, 3.0], [-3.0, -1.0, -2.0, 1.0]]),
        names=("a", "b"),
        arena=np.array([-5.0, -5.0, 5.0, 5.0]),
    )
    rng = np.random.default_rng(4)
    keep = 0.2
    for _ in range(50):
        around = rng.uniform(-4, 4, 2)
        if min(rect_distance(around, r) for r in world.racks) < keep:
            continue
        normals, bounds = obstacle_half_planes(around, world, keep)
        assert np.all(normals @ around <= bounds + 1e-9)  # the point they are built around satisfies them
        for p in rng.uniform(-5, 5, (200, 2)):
            if np.all(normals @ p <= bounds):
                assert all(rect_distance(p, r) >= keep - 1e-9 for r in world.racks)
                assert np.all(p >= world.arena[:2] + keep - 1e-9) and np.all(
                    p <= world.arena[2:] - keep + 1e-9
                )


def test_world_file_fields_are_checked() -> None:
    with pytest.raises(Exception, match=r"unknown key 'rack'"):
        world_from_dict({"rack": []})
    with pytest.raises(Exception, match=r"racks\[0\]\.y_max: expected a number"):
        world_from_dict({"racks": [{"x_min": 0, "x_max": 1, "y_min": 0}]})
    w = world_from_dict({"racks": [{"x_min": 0, "x_max": 1, "y_min": 0, "y_max": 2, "name": "A"}]})
    assert w.describe(0) == "A (x 0..1, y 0..2)"
