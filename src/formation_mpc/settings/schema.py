"""Settings: TOML files and ``--set`` overrides into validated, frozen objects.

Every tunable of the simulator is a field of one section below, with its
default documented beside it. Defaults are the paper's Table I for the single
leader; :func:`paper_config` gives the dual leader's Table I column too. A file
may give only some fields; the rest keep their defaults.

Each field is declared once: its type and default here, its doc in the
section's ``Attributes`` block, its unit, range, choices or vector length in
:func:`~formation_mpc.settings.spec.spec`. From that one declaration follow
the type and choice checks when a file or ``--set`` is read, the range check
in :func:`validate`, the TOML writer, ``formation-mpc config`` and
``docs/settings.md`` (:mod:`formation_mpc.settings.docs`; regenerate it with
``python -m formation_mpc.settings.docs docs/settings.md``, a test checks it is
current). Settings are validated once, after the file and the overrides are
merged (:func:`resolve_settings`).

A field may still be declared plainly (``margin_m: float = 0.05`` plus a
``need(...)`` line in :func:`validate`); converting it to the schema is two
lines: write its default as ``spec(0.05, unit="m", lo=0, hi=1.0)`` (``lo_open``
/ ``hi_open`` exclude a bound, ``choices=(...)`` lists strings,
``length=N`` fixes a vector's size) and delete its range ``need`` line.
``need`` lines stay for checks that relate fields to each other.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
import sys
import typing
import warnings
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from formation_mpc.errors import ConfigError, did_you_mean
from formation_mpc.settings.spec import PLAIN_DECIMAL, FieldSpec, field_spec, section_specs, spec

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass(frozen=True)
class MpcSettings:
    """Receding-horizon settings.

    Attributes
    ----------
    horizon : int
        Prediction horizon ``T`` in steps (Table I: 5).
    dt : float
        Sampling time and simulation step (s) (Table I: 0.05).
    max_iterations : int
        Largest number of re-linearizations per control step (authors' scripts: 5).
    du_tolerance : float
        Stop iterating when the summed absolute input change is below this
        (m/s^2 and rad/s added) (authors' scripts: 0.01).
    linearization : str
        Point and affine term of the linearized model (eq. 14): ``"trajectory"``
        (default: the predicted trajectory, speed included, and the exact
        ``C = f - A x_bar - B u_bar``) or ``"scripts"`` (the authors' scripts:
        ``predict_motion`` fills x, y and yaw of ``xbar`` but leaves its speed at
        0 after the measured first step, and ``get_linear_model_matrix`` returns
        ``C = np.zeros(NX)``; Single-Leader.py and Dual-Leader.py alike).
    prediction : str
        The prediction a robot shares with the others: ``"rollout"`` (default:
        the nonlinear model under the planned inputs) or ``"linear"`` (the
        scripts: ``pred_trajectories[i] = (ox, oy)``, the last QP's own
        linear-model states ``x.value``).
    """

    horizon: int = spec(5, lo=1, hi=200)
    dt: float = spec(0.05, unit="s", lo=1e-4, hi=1.0)
    max_iterations: int = spec(5, lo=1, hi=100)
    du_tolerance: float = spec(0.01, lo=0)
    linearization: str = spec("trajectory", choices=("trajectory", "scripts"))
    prediction: str = spec("rollout", choices=("rollout", "linear"))


@dataclass(frozen=True)
class WeightSettings:
    """Cost weights of eq. 8 (Table I).

    Attributes
    ----------
    q : tuple of 4 floats
        State tracking weights on ``x, y, theta, v`` for steps 1..T-1.
    qf : tuple of 4 floats
        Terminal state weights (Table I: same as ``q``).
    r : tuple of 2 floats
        Input weights on ``a, omega``.
    rd : tuple of 2 floats
        Input-rate weights on the change of ``a, omega`` between steps.
    formation_x, formation_y : float
        Formation weights ``w_x``, ``w_y`` on the global x and y components
        (eqs. 16-18).
    formation_theta : float
        Yaw alignment weight ``w_theta`` (eq. 16, single leader only).
    lateral : float
        Extra penalty on the cross-track error to the robot's own path.
    velocity : float
        Velocity tracking weight on ``v - v_ref``.
    heading : float
        Extra weight on ``(theta - theta_ref)^2``, every robot, beside ``q``'s
        (1/rad^2) (0: off, the paper's eq. 8; the authors' scripts add 1000,
        ``cost += 1000.0 * cvxpy.square(yaw_error)`` in ``linear_mpc_control``
        of both scripts).
    matching : float
        Velocity weight of a robot that matches its leader's speed with
        ``strategy.speed_adjust = "matching"`` (replaces ``velocity`` there)
        (10: Single-Leader.py, ``cost += 10.0 * cvxpy.square(v_error)``).
    terminal_stage : bool
        Whether the lateral, velocity, heading and formation rows weigh the
        last predicted state ``x_T`` too (true). The authors' scripts add them
        in ``for t in range(T)`` on ``x[:, t]``, i.e. on ``x_1 .. x_{T-1}`` only
        (``x_0`` is fixed), and ``x_T`` gets only ``Qf`` (false).
    jerk : float
        Weight on the second difference of the planned accelerations,
        ``sum_t (a_{t+2} - 2 a_{t+1} + a_t)^2`` (s^4/m^2) (0: off, eq. 8 has
        none; Single-Leader.py ``cost += 500.0 * cvxpy.square(jerk)``,
        Dual-Leader.py 100).
    rate_from_applied : bool
        Whether the input-rate cost ``rd`` and the yaw-rate-change bound also
        act between the input applied last and ``u_0`` (true, eq. 13 read
        across control steps). The scripts apply both only inside the
        horizon (``if t < (T - 1)``: ``u[:, t + 1] - u[:, t]``) (false).
    """

    q: tuple[float, ...] = spec((500.0, 500.0, 20.0, 1.0), lo=0, hi=1e9, length=4)
    qf: tuple[float, ...] = spec((500.0, 500.0, 20.0, 1.0), lo=0, hi=1e9, length=4)
    r: tuple[float, ...] = spec((0.1, 0.1), lo=0, lo_open=True, hi=1e9, length=2)
    rd: tuple[float, ...] = spec((0.5, 1.0), lo=0, hi=1e9, length=2)
    formation_x: float = spec(1000.0, lo=0, hi=1e9)
    formation_y: float = spec(3000.0, lo=0, hi=1e9)
    formation_theta: float = spec(500.0, lo=0, hi=1e9)
    lateral: float = spec(300.0, lo=0, hi=1e9)
    velocity: float = spec(5.0, lo=0, hi=1e9)
    heading: float = spec(0.0, unit="1/rad^2", lo=0, hi=1e9)
    matching: float = spec(10.0, lo=0, hi=1e9)
    terminal_stage: bool = spec(True)
    jerk: float = spec(0.0, unit="s^4/m^2", lo=0, hi=1e9)
    rate_from_applied: bool = spec(True)


@dataclass(frozen=True)
class LimitSettings:
    """Bounds of eqs. 10-13.

    Attributes
    ----------
    v_min : float
        Lowest speed (m/s) (-0.5: a slow creep backwards, so a robot that
        overshoots its goal can return; with 0 the dual-leader turn's rear
        robot stops 0.3 m past its goal for good; the authors' scripts used
        ``-v_max``).
    v_max : float
        Highest speed (m/s) (Table I: 5.0).
    a_max : float
        Largest acceleration magnitude (m/s^2) (Table I: 5.0).
    omega_max : float
        Largest yaw rate (rad/s) (Table I: 120 deg/s).
    domega_max : float
        Largest yaw acceleration (rad/s^2) (Table I: 5.0); the change of
        ``omega`` between steps is bounded by ``domega_max * dt``.
    """

    v_min: float = spec(-0.5, unit="m/s")
    v_max: float = spec(5.0, unit="m/s", lo=0, lo_open=True, hi=100)
    a_max: float = spec(5.0, unit="m/s^2", lo=0, lo_open=True, hi=1000)
    omega_max: float = spec(math.radians(120.0), unit="rad/s", lo=0, lo_open=True, hi=100)
    domega_max: float = spec(5.0, unit="rad/s^2", lo=0, lo_open=True, hi=1e4)


@dataclass(frozen=True)
class PathSettings:
    """Reference path construction.

    Attributes
    ----------
    ds : float
        Arc-length sampling of every path (m) (authors' scripts: 0.1).
    spline_bc : str
        Boundary condition of the cubic spline, ``"natural"`` (default; the
        authors' choice) or ``"not-a-knot"`` (scipy's default).
    search_window : int
        Samples searched ahead of the last nearest index, never back (10).
    sampling : str
        Where the spline is sampled: ``"arc-length"`` (default: every ``ds``
        metres along the curve) or ``"parameter"`` (the scripts' planner,
        ``cubic_spline_planner.calc_spline_course``: every ``ds`` of the
        chord-length parameter, ``np.arange(0, s[-1], ds)``, so samples are
        further apart than ``ds`` in a sharp turn and every index-based rule,
        look-ahead clamp and unlock gap, reaches further there).
    """

    ds: float = spec(0.1, unit="m", lo=1e-3, hi=1.0)
    spline_bc: str = spec("natural", choices=("natural", "not-a-knot"))
    search_window: int = spec(10, unit="samples", lo=1, hi=10_000)
    sampling: str = spec("arc-length", choices=("arc-length", "parameter"))


@dataclass(frozen=True)
class SpeedSettings:
    """Curvature speed profile (eq. 19).

    Attributes
    ----------
    cruise : float
        Target speed on straight stretches (m/s) (authors' scripts: 3.0).
    k_curv : float
        Curvature constant ``k_curv`` of eq. 19 (m/s * 1/m) (0.5).
    epsilon : float
        Regularization of eq. 19 (1/m) (1e-4).
    min_speed : float
        Floor of the profile before the end taper (m/s) (0.5).
    taper_samples : int
        The profile falls to 0 along a cosine over this many final samples (10).
    max_decel : float
        Braking limit of the profile (m/s^2): targets are lowered so none needs
        harder braking than this, before corners and the path end (2.0; the
        paper gives none; 0 switches it off). The speed boost is capped by
        the same limit towards the goal.
    profile : str
        Which curvature feeds eq. 19: ``"own-path"`` (default: each robot's own
        offset path, with a cosine taper to 0 at its end) or ``"scripts"``
        (the authors' ``run_formation_simulation``: the centerline's signed
        ``k / (1 - k |offset|)`` with ``|offset|`` the robot's distance from the
        formation centre, 0.354 m for every robot of the square, so all four
        share one profile; and ``calc_speed_profile``'s taper, whose factor
        ``0.5 (1 + cos(pi i / N))`` on sample ``-i`` is 0 ``N`` samples before
        the end and rises back to 0.98 at the last).
    reference_floor : float
        Reference speed at least this (m/s), except over the last
        ``end_zero_samples`` (0: off; Dual-Leader.py ``calc_ref_trajectory``:
        ``max(sp[index], 1.0) if index < ncourse - 5``).
    leader_floor : float
        The leading robots' (front row's) reference speed at least this, to
        the very end (m/s) (0: off; Dual-Leader.py:
        ``xref[3, :] = np.maximum(xref[3, :], 2.5)`` for robots 0 and 1).
    end_zero_samples : int
        Reference speed 0 at the last this many samples of a robot's path
        (0: off; both scripts' ``calc_ref_trajectory``: 5).
    """

    cruise: float = spec(3.0, unit="m/s", lo=0, lo_open=True)
    k_curv: float = spec(0.5, unit="m/s^2", lo=0, lo_open=True, hi=1e3)
    epsilon: float = spec(1e-4, unit="1/m", lo=0, lo_open=True, hi=1e3)
    min_speed: float = spec(0.5, unit="m/s", lo=0)
    taper_samples: int = spec(10, unit="samples", lo=0, hi=100_000)
    max_decel: float = spec(2.0, unit="m/s^2", lo=0)
    profile: str = spec("own-path", choices=("own-path", "scripts"))
    reference_floor: float = spec(0.0, unit="m/s", lo=0)
    leader_floor: float = spec(0.0, unit="m/s", lo=0)
    end_zero_samples: int = spec(0, unit="samples", lo=0, hi=100_000)


@dataclass(frozen=True)
class FormationSettings:
    """Formation geometry and curvature relaxation (eqs. 20-21).

    Attributes
    ----------
    shape : str
        ``"square"`` (four robots, 0 front-left, 1 front-right, 2 rear-left,
        3 rear-right), ``"grid:RxC:SPACING"`` (R rows front to back, C columns
        left to right, numbered row by row from the front-left) or a TOML file
        with ``offsets = [[along, lateral], ...]`` (m).
    spacing : float
        Side length of the square (m) (0.5); a grid's spacing when it names none.
    relax_sx, relax_sy : float
        Curvature sensitivities ``s_x``, ``s_y`` of eqs. 20-21 (m) (0.3, 0.5).
    payload_tolerance_m : float
        Largest shape error (any pair, sides and diagonals) the payload
        tolerates (m) (0.1: a fifth of the side); the payload margin metric is
        this minus the run's largest shape error.
    deadband_m : float
        Half-width of the allowed window on each formation x/y row (m): a
        deviation within it costs nothing, beyond it only the excess is
        penalized (0: off, the paper's plain squares; at most 10).
    offset_paths : str
        Each robot's own path: ``"lateral"`` (default: the centerline moved
        sideways by the robot's lateral offset, ending level with the
        robot's slot), ``"lateral-full"`` (Single-Leader.py's ``get_offset_path``:
        the same sideways move, every robot's path to the centerline's end) or
        ``"rigid"`` (Dual-Leader.py's ``run_formation_simulation``: the
        centerline moved by the whole rotated offset, so a rear robot's path
        lies ``along`` metres behind along the path).
    offset_yaw : str
        Heading that turns a pair's offset into x, y: ``"midpoint"`` (default:
        the centerline midway between the two robots' references) or
        ``"reference"`` (the scripts: ``yaw = xref[2, t]``, the robot's own
        reference heading at step ``t``).
    relax_curvature : str
        Curvature of eqs. 20-21: ``"path"`` (default: the centerline's at the
        same midway sample) or ``"reference-yaw"`` (the scripts:
        ``(xref[2, t + 1] - xref[2, t]) / (xref[3, t] * DT + 1e-3)``, the change
        of the robot's own consecutive reference headings).
    heading_target : str
        Target of the formation heading row ``w_theta``: ``"leader"`` (default:
        eq. 16's ``theta_0``, the leader's predicted heading) or ``"reference"``
        (the scripts: ``heading_error = x[2, t] - yaw`` with ``yaw = xref[2, t]``,
        the robot's own reference heading).
    """

    shape: str = spec("square")
    spacing: float = spec(0.5, unit="m", lo=0, lo_open=True, hi=100)
    relax_sx: float = spec(0.3, unit="m", lo=-100, hi=100)
    relax_sy: float = spec(0.5, unit="m", lo=-100, hi=100)
    payload_tolerance_m: float = spec(0.1, unit="m", lo=0, lo_open=True, hi=100)
    deadband_m: float = spec(0.0, unit="m", lo=0, hi=10)
    offset_paths: str = spec("lateral", choices=("lateral", "lateral-full", "rigid"))
    offset_yaw: str = spec("midpoint", choices=("midpoint", "reference"))
    relax_curvature: str = spec("path", choices=("path", "reference-yaw"))
    heading_target: str = spec("leader", choices=("leader", "reference"))


@dataclass(frozen=True)
class StrategySettings:
    """Coordination strategy and its reference mechanisms.

    Attributes
    ----------
    name : str
        ``"single"`` (robots 1-3 follow robot 0), ``"dual"`` (robots 0 and 1
        lead, 2 follows 0 and 3 follows 1) or ``"hybrid"`` (dual on straight
        stretches, single through sharp turns; the dual column of Table I).
    peer_coupling : str
        Dual-leader front coupling: ``"paper"`` (eq. 18, the y-component only),
        ``"full"`` (both components of the path-frame offset, weight ``w_y``
        on each) or ``"scripts"`` (Dual-Leader.py: both components with
        ``w_x`` and ``w_y`` and the heading row ``w_theta``, as for a rear
        robot: robots 0 and 1 get ``formation_constraint`` entries like 2 and 3).
    formation_frame : str
        Frame of the formation weights ``w_x``, ``w_y``: ``"global"`` (the
        paper's eqs. 16-17: global x and y, so after a 90-degree turn the
        strong ``w_x`` acts sideways) or ``"path"`` (``w_x`` along the path,
        ``w_y`` across it, whatever the heading).
    boost_gain : float
        Speed boost per metre of along-track lag behind the leader (1/s) (1.5).
    boost_cap : float
        Largest speed boost (m/s) (1.0).
    unlock_gap_m : float
        A rear robot's reference may reach at most to its leader's progress
        minus this gap along the path (m) (0.4).
    unlock_curvature_gain : float
        The unlock limit moves forward by ``gain * |kappa|`` metres in curves
        (m^2), at most by ``unlock_gap_m`` (0.2).
    lookahead_speed : str
        Speed that spaces the reference points over the horizon:
        ``"reference"`` (the speed profile at the nearest sample; default) or
        ``"measured"`` (the robot's own speed, as in the authors' scripts,
        which bunches the references of a robot that has slowed down at its
        own position and holds it back: rear robots stall in the turn).
    hybrid_enter_curvature : float
        Hybrid: switch to the single leader when the centerline curvature
        ahead exceeds this (1/m) (0.6, a radius below 1.7 m: above the curved
        path's gentle bends, 0.40 at most, below the turn's corner, 1.24).
    hybrid_exit_curvature : float
        Hybrid: back to the dual leader when the curvature ahead falls below
        this (1/m) (0.3; the gap to the enter threshold is the hysteresis).
    hybrid_lookahead_m : float
        Hybrid: distance ahead of the front row over which curvature is read
        (m) (2.0: at the 0.5 m/s the profile asks in a sharp corner, 4 s ahead,
        and at cruise the braking distance to it).
    hybrid_min_dwell_s : float
        Hybrid: least time between two switches (s) (1.0).
    hybrid_blend_s : float
        Hybrid: time over which formation weights move from one graph to the
        other after a switch (s) (0.5).
    lookahead_max_samples : int
        The horizon's reference reaches at most this many samples beyond the
        nearest point (10: 1 m, more than the 0.75 m a robot at 3 m/s covers
        in the 0.25 s horizon, so it binds only above cruise speed; the
        authors' scripts clamp to 2 (single) or 5 (dual) samples, which caps
        the formation's speed well below the profile).
    single_graph : str
        Single leader's graph: ``"star"`` (default, eq. 16: robots 1-3 follow
        robot 0, robots behind it unlocked by it) or ``"scripts"``
        (Single-Leader.py: ``leader_idx = 0 if i in [1, 2] else 1``, robot 3
        follows robot 1; and ``if i != 0: unlock_limit = ...``, robot 1, level
        with robot 0, is unlocked by robot 0 too).
    peer_prediction : str
        Prediction a front robot reads of a peer not yet solved in this step:
        ``"shifted"`` (default: last step's, shifted by one step) or
        ``"previous"`` (Dual-Leader.py: robot 0 reads ``pred_trajectories[1]``
        as robot 1 left it last step, index ``t`` against its own ``t``).
    unlock_rule : str
        Path unlocking (IV-F): ``"gap"`` (default: per horizon step, the
        leader's reference sample minus ``unlock_gap_m``, moved forward by
        ``unlock_curvature_gain |kappa|``) or ``"scripts"`` (both scripts: one
        limit for the whole horizon, the leader's nearest sample minus
        ``unlock_samples``, plus ``round(|offset| kappa unlock_shift_gain)``
        samples with the signed centerline curvature ``kappa`` at the leader's
        nearest sample and ``|offset|`` the rear robot's distance from the
        formation centre).
    unlock_samples : int
        Scripts' unlock: samples behind the leader's nearest (4:
        ``max(0, target_inds[0] - 4)``).
    unlock_shift_gain : float
        Scripts' unlock: curvature shift gain (m) (4:
        ``int(round(offset_mag * kappa * 4))``).
    speed_adjust : str
        How a follower adjusts its speed to its leader: ``"boost"`` (default,
        IV-E: the reference speed is raised by ``boost_gain`` times the
        along-track lag, capped by ``boost_cap``), ``"matching"``
        (Single-Leader.py's "dynamic speed matching": the velocity row's target
        becomes ``v_ref - boost_gain (p - p_leader) . d + matching_bias |d|``
        with ``d`` the unrotated formation offset to the leader, weighted
        ``weights.matching``: a robot further behind than ``d`` is asked to go
        slower, the opposite of IV-E) or ``"none"`` (Dual-Leader.py: its
        ``apply_speed_matching = False``).
    matching_bias : float
        ``"matching"``: extra target speed per metre of offset to the leader
        (1/s) (0.5: ``target_speed += 0.5 * offset_mag``).
    """

    name: str = spec("single", choices=("single", "dual", "hybrid"))
    peer_coupling: str = spec("paper", choices=("paper", "full", "scripts"))
    formation_frame: str = spec("global", choices=("global", "path"))
    boost_gain: float = spec(1.5, unit="1/s", lo=0, hi=1e3)
    boost_cap: float = spec(1.0, unit="m/s", lo=0, hi=100)
    unlock_gap_m: float = spec(0.4, unit="m", lo=0, hi=1e3)
    unlock_curvature_gain: float = spec(0.2, unit="m^2", lo=0, hi=1e3)
    lookahead_speed: str = spec("reference", choices=("measured", "reference"))
    lookahead_max_samples: int = spec(10, unit="samples", lo=0, hi=10_000)
    hybrid_enter_curvature: float = spec(0.6, unit="1/m", lo=0, lo_open=True)
    hybrid_exit_curvature: float = spec(0.3, unit="1/m", lo=0)
    hybrid_lookahead_m: float = spec(2.0, unit="m", lo=0, lo_open=True, hi=1e3)
    hybrid_min_dwell_s: float = spec(1.0, unit="s", lo=0, hi=1e3)
    hybrid_blend_s: float = spec(0.5, unit="s", lo=0, hi=1e3)
    single_graph: str = spec("star", choices=("star", "scripts"))
    peer_prediction: str = spec("shifted", choices=("shifted", "previous"))
    unlock_rule: str = spec("gap", choices=("gap", "scripts"))
    unlock_samples: int = spec(4, unit="samples", lo=0, hi=10_000)
    unlock_shift_gain: float = spec(4.0, unit="m", lo=-1e3, hi=1e3)
    speed_adjust: str = spec("boost", choices=("boost", "matching", "none"))
    matching_bias: float = spec(0.5, unit="1/s", lo=0, hi=1e3)


@dataclass(frozen=True)
class GoalSettings:
    """When a run ends.

    Attributes
    ----------
    tolerance : float
        Every robot within this distance of its own path end (m) (0.2).
    stop_speed : float
        ... and slower than this (m/s) (0.2).
    max_time_s : float
        Simulated time after which the run ends as ``timeout`` (s) (60).
    """

    tolerance: float = spec(0.2, unit="m", lo=0, lo_open=True, hi=1e3)
    stop_speed: float = spec(0.2, unit="m/s", lo=0, lo_open=True, hi=100)
    max_time_s: float = spec(60.0, unit="s", lo=0, lo_open=True, hi=1e6)


@dataclass(frozen=True)
class NoiseSettings:
    """Noise and disturbances, all drawn from one generator seeded per run.

    Attributes
    ----------
    initial_position_std : float
        Standard deviation of each robot's start position, per axis (m) (0).
    initial_heading_std : float
        Standard deviation of each robot's start heading (rad) (0).
    measurement_position_std, measurement_heading_std, measurement_speed_std : float
        Standard deviations of the state each controller measures (m, rad,
        m/s) (0); the robots move by their true state.
    actuation_std : float
        Standard deviation added to each applied acceleration (m/s^2) and
        yaw rate (rad/s) (0).
    control_delay_steps : int
        Steps between planning an input and applying it (0).
    seed : int
        Seed of the run's random generator, 0 to 2**63 - 1; -1 (default) draws
        one per run. The seed a run used is written to its ``metrics.json``
        and ``config.toml``, so the run can be repeated exactly.
    """

    initial_position_std: float = spec(0.0, unit="m", lo=0, hi=100)
    initial_heading_std: float = spec(0.0, unit="rad", lo=0, hi=100)
    measurement_position_std: float = spec(0.0, unit="m", lo=0, hi=100)
    measurement_heading_std: float = spec(0.0, unit="rad", lo=0, hi=100)
    measurement_speed_std: float = spec(0.0, unit="m/s", lo=0, hi=100)
    actuation_std: float = spec(0.0, unit="m/s^2, rad/s", lo=0, hi=100)
    control_delay_steps: int = spec(0, unit="steps", lo=0, hi=100)
    seed: int = spec(-1, lo=-1, hi=2**63 - 1)


@dataclass(frozen=True)
class FaultSettings:
    """Injected faults and the team's reaction to a formation break.

    Attributes
    ----------
    stop_robot : int
        Robot that stops dead (speed 0, no more motion) at ``stop_time_s``;
        -1 for none.
    stop_time_s : float
        When it stops (s).
    slow_robot : int
        Robot with a lower speed limit than the rest; -1 for none.
    slow_v_max : float
        That robot's speed limit (m/s).
    break_tolerance_m : float
        A pair further than this beyond its nominal distance is a
        formation break: every robot brakes at up to ``a_max`` and the run
        ends ``aborted`` once all are at rest (1.2 m: above the largest
        deviation the paper's own scenarios reach in the sharp turn, so only
        a real break trips it; 0 switches the monitor off). Every pair is
        checked, diagonals included.
    stop_decel : float
        Deceleration of the stopped robot to rest (m/s^2) (5.0: its brakes at
        ``a_max``); 0 stops it dead within one step, an impact that no
        controller within ``a_max`` can avoid for a robot close behind.
    squeeze_clearance_m : float
        A pair whose surfaces come closer than this is squeezed: the team
        brakes and the run ends ``aborted`` (m) (0.02; the safety filter keeps
        ``safety.margin_m``, so only a disturbance beyond it trips this).
    gap_speed_mps : float
        A robot whose measured speed falls this far below what it predicted
        for itself, summed over ``gap_window_s``, has a fault: the team brakes
        and the run ends ``aborted`` (m/s) (0.3; 0 switches it off).
    gap_window_s : float
        Window of that sum (s) (0.5; at least one step).
    """

    stop_robot: int = spec(-1, lo=-1)
    stop_time_s: float = spec(0.0, unit="s", lo=0)
    slow_robot: int = spec(-1, lo=-1)
    slow_v_max: float = spec(1.0, unit="m/s", lo=0, lo_open=True)
    break_tolerance_m: float = spec(1.2, unit="m", lo=0)
    stop_decel: float = spec(5.0, unit="m/s^2", lo=0, hi=1000)
    squeeze_clearance_m: float = spec(0.02, unit="m", lo=0, hi=1.0)
    gap_speed_mps: float = spec(0.3, unit="m/s", lo=0, hi=100)
    gap_window_s: float = spec(0.5, unit="s", lo=0, lo_open=True, hi=100)


@dataclass(frozen=True)
class RobotSettings:
    """The robots' bodies.

    Attributes
    ----------
    radius_m : float
        Radius of each robot's disc footprint (m) (0.15). Two footprints that
        overlap are a contact; a run with a contact ends ``collision``.
    """

    radius_m: float = spec(0.15, unit="m", lo=0, lo_open=True, hi=5.0)


@dataclass(frozen=True)
class SafetySettings:
    """What keeps the bodies apart.

    Attributes
    ----------
    margin_m : float
        Clearance kept beyond touching, surface to surface (m) (0.05): the
        controller and the filter keep centres at least ``2 radius + margin``
        apart.
    avoidance : bool
        Separation constraints in every robot's QP, against each neighbour's
        shared prediction (true).
    filter : bool
        The safety filter between the controllers and the plant (true).
    noise_sigmas : float
        The filter widens every pair's keep-out by this many standard
        deviations of the pair's relative position in its state estimate
        (position and heading uncertainty, the latter over the braking
        distance; each robot's distance from racks and walls by this many of
        one robot's), so that the clearance it keeps between estimated states
        also holds, with that confidence, between the true ones (3.0; no
        widening without measurement noise; 0 for none).
    stop_on_contact : bool
        Whether a contact or a squeeze (``faults.squeeze_clearance_m``) brakes
        the team and ends the run (true). False runs on as the authors'
        scripts, whose robots were points, did: the first contact is kept and
        the run's outcome is still ``collision`` (never ``goal``), with
        ``time_to_goal_s`` empty and ``goal_reached_s`` the time the team
        reached its goal all the same (the ``paper-scripts`` presets).
    """

    margin_m: float = spec(0.05, unit="m", lo=0, hi=1.0)
    avoidance: bool = spec(True)
    filter: bool = spec(True)
    noise_sigmas: float = spec(3.0, lo=0, hi=10.0)
    stop_on_contact: bool = spec(True)


@dataclass(frozen=True)
class EstimatorSettings:
    """Each robot's state estimator: an extended Kalman filter on the unicycle.

    The filter predicts with the robot's commanded inputs and corrects with
    its noisy measurement; the robot plans from the estimate and shares
    predictions built from it (:mod:`formation_mpc.sim.ekf`). The
    standard deviations are the filter's noise model, not the noise drawn
    (that is ``[noise]``).

    Attributes
    ----------
    enabled : bool
        Filter the measurements (false: plan from the raw measurement, as
        the paper does).
    position_std_m : float
        Assumed measurement noise of x and y (m) (0.02).
    heading_std_rad : float
        Assumed measurement noise of the heading (rad) (0.02).
    speed_std : float
        Assumed measurement noise of the speed (m/s) (0.02).
    accel_std : float
        Assumed noise on the applied acceleration (m/s^2) (0.04).
    yaw_rate_std : float
        Assumed noise on the applied yaw rate (rad/s) (0.04).
    """

    enabled: bool = spec(False)
    position_std_m: float = spec(0.02, unit="m", lo=0, hi=100)
    heading_std_rad: float = spec(0.02, unit="rad", lo=0, hi=100)
    speed_std: float = spec(0.02, unit="m/s", lo=0, hi=100)
    accel_std: float = spec(0.04, unit="m/s^2", lo=0, hi=100)
    yaw_rate_std: float = spec(0.04, unit="rad/s", lo=0, hi=100)


@dataclass(frozen=True)
class Settings:
    """All sections of a run's configuration."""

    mpc: MpcSettings = field(default_factory=MpcSettings)
    weights: WeightSettings = field(default_factory=WeightSettings)
    limits: LimitSettings = field(default_factory=LimitSettings)
    path: PathSettings = field(default_factory=PathSettings)
    speed: SpeedSettings = field(default_factory=SpeedSettings)
    formation: FormationSettings = field(default_factory=FormationSettings)
    strategy: StrategySettings = field(default_factory=StrategySettings)
    goal: GoalSettings = field(default_factory=GoalSettings)
    noise: NoiseSettings = field(default_factory=NoiseSettings)
    faults: FaultSettings = field(default_factory=FaultSettings)
    robot: RobotSettings = field(default_factory=RobotSettings)
    safety: SafetySettings = field(default_factory=SafetySettings)
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)


STRATEGIES: tuple[str, ...] = field_spec(StrategySettings, "name").choices or ()  # type: ignore[union-attr]
# named variants: a strategy plus settings, e.g. for `compare --strategies dual-full`
STRATEGY_VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "dual-full": ("dual", {"strategy": {"peer_coupling": "full"}}),
}
# vector lengths and choices of fields declared plainly (without ``spec``); a ``spec`` declares its own
_VECTOR_LENGTHS: dict[tuple[str, str], int] = {}
_CHOICES: dict[tuple[str, str], tuple[str, ...]] = {}
MAX_FILE_BYTES = 1_000_000
"""Largest settings or formation file read (bytes); a real one is a few kB."""


def paper_config(strategy: str = "single") -> Settings:
    """The paper's Table I settings for ``strategy`` (``"single"`` or ``"dual"``).

    Settings are frozen, so the one object per strategy is built once and shared.
    """
    if not isinstance(strategy, str) or strategy not in STRATEGIES:
        raise ConfigError(f"strategy.name: expected one of {', '.join(STRATEGIES)}, got {strategy!r}")
    return _paper_config(strategy)


@functools.cache
def _paper_config(strategy: str) -> Settings:
    """:func:`paper_config` of a known strategy name (a cache of a pure function)."""
    if strategy not in STRATEGIES:
        raise ConfigError(f"strategy.name: expected one of {', '.join(STRATEGIES)}, got {strategy!r}")
    base = Settings()
    if strategy == "single":
        return base
    q = (1000.0, 1000.0, 20.0, 1.0)
    return replace(
        base,
        weights=replace(base.weights, q=q, qf=q, formation_x=8000.0, formation_theta=1000.0),
        strategy=replace(base.strategy, name=strategy),
    )


def _suggest(word: str, options: list[str]) -> str:
    return did_you_mean(word, options)


def _coerce(section: str, name: str, kind: Any, value: Any, where: str) -> Any:
    label = f"{where}{section}.{name}"
    meta = field_spec(_section_class(section), name)
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{label}: expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{label}: expected a finite number, got {value!r}")
        if abs(value) > 1e12:
            raise ConfigError(f"{label}: expected a number of magnitude at most 1e12, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ConfigError(f"{label}: expected a whole number, got {value!r}")
        if abs(value) > 10**9 and (section, name) != ("noise", "seed"):
            raise ConfigError(f"{label}: expected a whole number of magnitude at most 1e9, got {value!r}")
        return int(value)
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{label}: expected a string, got {value!r}")
        choices = meta.choices if meta is not None and meta.choices else _CHOICES.get((section, name))
        if choices and value not in choices:
            raise ConfigError(
                f"{label}: expected one of {', '.join(choices)}, got {value!r}"
                + _suggest(value, list(choices))
            )
        return value
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{label}: expected true or false, got {value!r}")
        return value
    if typing.get_origin(kind) is tuple:
        length = meta.length if meta is not None and meta.length else _VECTOR_LENGTHS.get((section, name))
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{label}: expected a list of {length} numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise ConfigError(f"{label}: expected {length} numbers, got {len(value)}")
        return tuple(_coerce(section, name, float, v, where) for v in value)
    raise ConfigError(f"{label}: unsupported field type {kind!r}")  # pragma: no cover


@functools.cache
def _type_hints(cls: type) -> dict[str, Any]:
    """``typing.get_type_hints(cls)``, evaluated once per class (it is slow, and read per field)."""
    return typing.get_type_hints(cls)


QuickTest = typing.Callable[[Any], bool]


@functools.cache
def _field_checks(cls: type) -> tuple[tuple[str, QuickTest | None, FieldSpec | None], ...]:
    """Per field of section ``cls``: its name, a quick test of a value, its spec; for :func:`_validate`.

    The test is true only for a value that :func:`_coerce` would pass as it is
    (a ``float`` of magnitude at most 1e12, an ``int`` of at most 1e9 but
    ``noise.seed``, a ``bool``, a ``str`` among the choices, a tuple of such
    floats of the right length) and whose spec finds no problem with it; for
    any other value (or field) :func:`_validate` runs the full check, which
    then gives the message. Read once per class (a cache of a pure function
    of the class's declaration).
    """
    hints = _type_hints(cls)
    out = []
    for key, meta in section_specs(cls).items():
        out.append((key, _quick_test(cls, key, hints[key], meta), meta))
    return tuple(out)


def _quick_test(cls: type, key: str, kind: Any, meta: FieldSpec | None) -> QuickTest | None:
    """The quick test of :func:`_field_checks` for field ``key`` of type ``kind``, None for none."""
    choices = (meta is not None and meta.choices) or _CHOICES.get((_section_name(cls), key))
    if meta is not None and meta.choices is not None and kind is not str:
        return None
    admits = meta.admits if meta is not None else (lambda _v: True)

    def number(v: Any) -> bool:
        return type(v) is float and -1e12 <= v <= 1e12 and admits(v)

    if kind is float:
        return number
    if kind is int and (cls, key) != (NoiseSettings, "seed"):
        return lambda v: type(v) is int and -(10**9) <= v <= 10**9 and admits(float(v))
    if kind is bool:
        return lambda v: type(v) is bool
    if kind is str:
        if meta is not None and meta.choices is not None and meta.choices != choices:
            return None
        return lambda v: type(v) is str and (not choices or v in choices)
    if typing.get_origin(kind) is tuple:
        length = (meta is not None and meta.length) or _VECTOR_LENGTHS.get((_section_name(cls), key))
        return lambda v: type(v) is tuple and (length is None or len(v) == length) and all(map(number, v))
    return None


def _section_name(cls: type) -> str:
    """The field of :class:`Settings` that holds section ``cls``."""
    return next(name for name, kind in _type_hints(Settings).items() if kind is cls)


def _section_class(name: str) -> type:
    return _type_hints(Settings)[name]


def _merge(
    settings: Settings, data: dict[str, Any], where: str, origins: dict[str, str] | None = None
) -> Settings:
    """``settings`` with the fields of ``data`` replaced, each type-checked; no range checks yet.

    ``origins`` records, per ``section.field`` replaced, the message prefix of
    its source (``where``).
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where}expected a table of sections, got {data!r}")
    if not data:
        return settings
    section_names = [f.name for f in fields(Settings)]
    changes: dict[str, Any] = {}
    for section, values in data.items():
        if section not in section_names:
            raise ConfigError(f"{where}unknown section [{section}]" + _suggest(section, section_names))
        if not isinstance(values, dict):
            raise ConfigError(f"{where}[{section}] must be a table of fields, got {values!r}")
        cls = _section_class(section)
        hints = _type_hints(cls)
        current = changes.get(section, getattr(settings, section))
        updates = {}
        for name, value in values.items():
            if name not in hints:
                raise ConfigError(
                    f"{where}unknown key {section}.{name}"
                    + _suggest(name, list(hints))
                )
            updates[name] = _coerce(section, name, hints[name], value, where)
            if origins is not None:
                origins[f"{section}.{name}"] = where
        changes[section] = replace(current, **updates)
    return replace(settings, **changes)


def apply_overrides(settings: Settings, data: dict[str, Any], where: str = "") -> Settings:
    """``settings`` with the fields of nested mapping ``data`` replaced, then validated.

    Parameters
    ----------
    data : dict
        ``{section: {field: value}}`` as read from TOML.
    where : str
        Prefix for error messages, such as ``"run.toml: "``.

    Raises
    ------
    ConfigError
        For an unknown section or field (with the nearest valid name), a
        value of the wrong type, or settings that contradict each other.
    """
    result = _merge(settings, data, where)
    validate(result, where)
    return result


def validate(settings: Settings, where: str = "") -> None:
    """Check types, value ranges and consistency; raise :class:`ConfigError` naming the field.

    Ranges and choices come from each field's :func:`~formation_mpc.settings.spec.spec`;
    the ``need`` lines below check what relates fields to each other (and the
    ranges of fields declared plainly).
    """
    _validate(settings, lambda name: where)


def _validate(settings: Settings, origin: typing.Callable[[str], str]) -> None:
    """:func:`validate`, with the message prefix of each field from ``origin(section.field)``."""
    if not isinstance(settings, Settings):
        raise ConfigError(f"settings: expected formation_mpc Settings, got {type(settings).__name__}")
    s = settings
    for section in fields(Settings):
        cls = _section_class(section.name)
        values = getattr(s, section.name)
        if not isinstance(values, cls):
            kind = type(values).__name__
            raise ConfigError(f"settings.{section.name}: expected {cls.__name__}, got {kind}")
        for key, passes, meta in _field_checks(cls):
            value = getattr(values, key)
            if passes is not None and passes(value):
                continue
            name = f"{section.name}.{key}"
            coerced = _coerce(section.name, key, _type_hints(cls)[key], value, origin(name))
            problem = meta.problem(coerced) if meta is not None else None
            if problem is not None:
                raise ConfigError(f"{origin(name)}{name}: expected {problem}, got {value!r}")

    def need(ok: bool, name: str, what: str) -> None:
        if not ok:
            section, key = name.split(".")
            value = getattr(getattr(s, section), key)
            raise ConfigError(f"{origin(name)}{name}: expected {what}, got {value!r}")

    lim = s.limits
    need(lim.v_min < lim.v_max, "limits.v_min", f"below limits.v_max = {lim.v_max}")
    need(lim.v_min >= -lim.v_max, "limits.v_min", f"at least -limits.v_max = {-lim.v_max}")
    need(
        lim.v_min < s.goal.stop_speed, "limits.v_min",
        f"below goal.stop_speed = {s.goal.stop_speed} (else no robot can ever stop at its goal)",
    )
    # the nearest-sample search moves at most search_window samples per step: a faster robot is lost
    follow = s.path.search_window * s.path.ds / s.mpc.dt
    need(
        follow >= lim.v_max, "path.search_window",
        f"at least {math.ceil(lim.v_max * s.mpc.dt / s.path.ds - 1e-9)} samples at path.ds = {s.path.ds:g} m "
        f"and mpc.dt = {s.mpc.dt:g} s (the search follows a robot at up to search_window * ds / dt = "
        f"{follow:.3g} m/s, less than limits.v_max = {lim.v_max:g} m/s)",
    )
    sp = s.speed
    need(sp.cruise <= lim.v_max, "speed.cruise", f"at most limits.v_max = {lim.v_max}")
    need(sp.min_speed <= sp.cruise, "speed.min_speed", f"between 0 and speed.cruise = {sp.cruise}")
    need(sp.max_decel <= lim.a_max, "speed.max_decel", f"between 0 and limits.a_max = {lim.a_max}")
    for name in ("reference_floor", "leader_floor"):
        need(getattr(sp, name) <= lim.v_max, f"speed.{name}", f"a speed in [0, limits.v_max = {lim.v_max}]")
    need(bool(s.formation.shape.strip()), "formation.shape", "square, grid:RxC:SPACING or a TOML file")
    st = s.strategy
    need(
        st.hybrid_exit_curvature <= st.hybrid_enter_curvature, "strategy.hybrid_exit_curvature",
        f"between 0 and strategy.hybrid_enter_curvature = {st.hybrid_enter_curvature}",
    )
    g = s.goal
    need(
        g.max_time_s / s.mpc.dt <= 1e6, "goal.max_time_s",
        f"at most 1e6 steps of mpc.dt = {s.mpc.dt} s, i.e. at most {1e6 * s.mpc.dt:g} s",
    )
    fa = s.faults
    need(fa.slow_v_max <= lim.v_max, "faults.slow_v_max", f"a speed in (0, limits.v_max = {lim.v_max}]")


class SettingsWarning(UserWarning):
    """Valid settings that combine into something slower or weaker than they seem; the message says what."""


def warn_about(settings: Settings) -> None:
    """:class:`SettingsWarning` for valid combinations that quietly hold a run back.

    The horizon's reference reaches at most ``strategy.lookahead_max_samples``
    samples of ``path.ds`` ahead, over ``mpc.horizon`` steps of ``mpc.dt``:
    when that asks for less than ``speed.cruise``, the formation runs slower
    than its speed profile (measured on the straight path, single leader:
    top speed 1.3 m/s instead of 3.1 with ``path.ds = 0.001``, 1.8 m/s with
    ``lookahead_max_samples = 2``, 2.7 m/s with ``mpc.horizon = 10``).
    """
    s = settings
    reach = s.strategy.lookahead_max_samples * s.path.ds
    asks = reach / (s.mpc.horizon * s.mpc.dt)
    if asks < s.speed.cruise:
        warnings.warn(
            f"strategy.lookahead_max_samples: {s.strategy.lookahead_max_samples} samples of path.ds = "
            f"{s.path.ds:g} m let the reference reach {reach:.3g} m ahead over the "
            f"{s.mpc.horizon * s.mpc.dt:g} s horizon, which asks for {asks:.3g} m/s, less than "
            f"speed.cruise = {s.speed.cruise:g} m/s: the formation will run slower than its speed profile",
            SettingsWarning,
            stacklevel=3,
        )


class CommandLineOverrides(list):
    """``--set`` items as the command line gives them: errors then name ``--set``.

    A plain list of ``"section.field=value"`` strings (the Python API) gives
    messages that name the settings field alone.
    """

    source = "--set"


_NOT_DECIMAL = re.compile(r"\d_\d|(?<![\w.])[+-]?0[xob]", re.ASCII)


def _override_value(raw: str, label: str) -> Any:
    """The value of one override: a plain decimal number, else TOML, else the bare word."""
    if PLAIN_DECIMAL.fullmatch(raw):
        return int(raw) if raw.lstrip("+-").isdigit() else float(raw)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw
    if not isinstance(value, str) and _NOT_DECIMAL.search(raw):
        raise ConfigError(f"{label}: expected plain decimal numbers (such as 50 or 0.5), got {raw!r}")
    return value


def parse_set(assignments: list[str], source: str = "--set") -> dict[str, dict[str, Any]]:
    """``["section.field=value", ...]`` into a nested mapping.

    Values are read as TOML (``3``, ``0.5``, ``"full"``, ``[1, 2]``, ``true``);
    a bare word that is not valid TOML is taken as a string. Numbers must be
    plain ASCII decimals: ``5_0`` or ``0x10`` are refused. ``source`` names the
    items in messages (``"--set"`` on the command line, ``"overrides"`` in
    the Python API).
    """
    if not isinstance(assignments, (list, tuple)) or not all(isinstance(a, str) for a in assignments):
        raise ConfigError(
            f"overrides: expected a list of 'section.field=value' strings, got {assignments!r}"
        )
    data: dict[str, dict[str, Any]] = {}
    for item in assignments:
        if "=" not in item:
            raise ConfigError(f"{source} {item!r}: expected section.field=value")
        key, raw = item.split("=", 1)
        key = key.strip()
        if key.count(".") != 1 or not all(key.split(".")):
            raise ConfigError(f"{source} {item!r}: expected a key of the form section.field")
        section, name = key.split(".")
        label = f"{source} {key}" if source == "--set" else key
        data.setdefault(section, {})[name] = _override_value(raw.strip(), label)
    return data


def read_text_file(path: Path, what: str, max_bytes: int = MAX_FILE_BYTES) -> str:
    """A small UTF-8 text file (a byte-order mark is dropped), every failure a one-line :class:`InputError`.

    Parameters
    ----------
    path : Path
        The file.
    what : str
        What the file should be, for messages (``"config file"``).
    max_bytes : int
        Largest size read; a larger file (or a device such as ``/dev/zero``)
        is refused before it fills memory.
    """
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            raw = handle.read(max_bytes + 1)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such {what}") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder, expected a {what}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {what} ({exc.strerror})") from None
    if len(raw) > max_bytes:
        raise ConfigError(f"{path}: larger than {max_bytes} bytes, not a {what}")
    if b"\x00" in raw:
        raise ConfigError(f"{path}: binary file, expected a {what}")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not UTF-8 text, expected a {what}") from None


def load_toml(path: Path, what: str = "config file") -> dict[str, Any]:
    """Read a TOML file, turning every failure into a one-line :class:`ConfigError`."""
    text = re.sub(r"\r(?!\n)", "\n", read_text_file(path, what))  # a lone CR (old Mac files) ends a line too
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None


def resolve_settings(
    strategy: str | None = None,
    config_file: Path | None = None,
    overrides: list[str] | None = None,
    preset: str | None = None,
) -> Settings:
    """Settings from the paper defaults, a preset, a config file and ``--set`` overrides.

    The paper's Table I column of the chosen strategy is the base (a variant
    such as ``"dual-full"`` adds its settings to it); a config file, then the
    overrides, replace fields of it. ``strategy`` (the CLI's ``--strategy``)
    wins over a strategy named in the file. With ``preset`` (a name of
    :mod:`formation_mpc.settings.presets`), the preset's sections for the
    strategy (without a strategy, the preset's own) come first over its Table I
    column, then the variant, the file and the overrides. The merged settings are
    validated once, so a file value that an override makes consistent is
    accepted; a message names the source of the field it is about.
    Settings of a strategy and overrides alone (no file, no preset) are
    resolved once per distinct input: they are frozen, so the one object is shared.
    """
    if (
        config_file is None and preset is None and (strategy is None or type(strategy) is str)
        and (overrides is None or type(overrides) in (list, tuple, CommandLineOverrides))
        and all(type(item) is str for item in overrides or ())
    ):
        return _resolved(strategy, tuple(overrides or ()), getattr(overrides, "source", "overrides"))
    source = getattr(overrides, "source", "overrides")
    file_data = load_toml(config_file) if config_file is not None else {}
    set_data = parse_set(overrides or [], source)
    variant: dict[str, Any] = {}
    if strategy in STRATEGY_VARIANTS:
        strategy, variant = STRATEGY_VARIANTS[strategy]
    chosen = strategy
    if chosen is None:
        for data in (set_data, file_data):
            section = data.get("strategy")
            name = section.get("name") if isinstance(section, dict) else None
            if name is not None:
                chosen = name
                break
    if chosen is not None and chosen not in STRATEGIES:
        names = [*STRATEGIES, *STRATEGY_VARIANTS]
        raise ConfigError(
            f"strategy.name: expected one of {', '.join(names)}, got {chosen!r}"
            + _suggest(str(chosen), names)
        )
    origins: dict[str, str] = {}
    if preset is not None:
        from formation_mpc.settings.preset_files import preset_for

        named = preset_for(preset, chosen)
        settings = _merge(paper_config(named.strategy or "single"), named.data, f"{named.file}: ", origins)
    else:
        settings = paper_config(chosen or "single")
    settings = _merge(settings, variant, "", origins)
    settings = _merge(settings, file_data, f"{config_file}: ", origins)
    settings = _merge(settings, set_data, f"{source} " if source == "--set" else "", origins)
    if strategy is not None and settings.strategy.name != strategy:
        settings = replace(settings, strategy=replace(settings.strategy, name=strategy))
    _validate(settings, lambda name: origins.get(name, ""))
    return settings


class _Overrides(list):
    """Override items with the ``source`` their messages name, as :func:`_resolved` hands them on."""

    def __init__(self, items: tuple[str, ...], source: str) -> None:
        super().__init__(items)
        self.source = source


@functools.lru_cache(maxsize=64)
def _resolved(strategy: str | None, overrides: tuple[str, ...], source: str) -> Settings:
    """:func:`resolve_settings` of a strategy and overrides alone (a cache of a pure function)."""
    return resolve_settings(strategy, None, _Overrides(overrides, source), None)


def to_dict(settings: Settings) -> dict[str, dict[str, Any]]:
    """Nested plain mapping of ``settings`` (lists for vectors), for TOML or JSON."""
    out: dict[str, dict[str, Any]] = {}
    for section in fields(settings):
        values = dataclasses.asdict(getattr(settings, section.name))
        out[section.name] = {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}
    return out


def to_toml(settings: Settings) -> str:
    """``settings`` as TOML text that :func:`resolve_settings` reads back unchanged."""
    lines: list[str] = []
    for section, values in to_dict(settings).items():
        lines.append(f"[{section}]")
        for name, value in values.items():
            lines.append(f"{name} = {_toml_value(value)}")
        lines.append("")
    return "\n".join(lines)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return str(value)

