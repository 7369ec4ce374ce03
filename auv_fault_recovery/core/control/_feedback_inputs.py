# Copyright 2026 auv_fault_recovery contributors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.


"""
The feedback kernel's inputs, built on the host: named tuples of arrays, and the law's constants.

_feedback_kernel.run passes the kernel a few structured arguments (LawConstants, TaskInputs,
ModelConstants, HorizonInputs, RunInputs, Outputs) instead of their 59 fields one by one; numba
compiles named tuples of arrays like any tuple, and the kernel unpacks them by name. The law's
constants come from allocation.PlanarAllocation and feedback.FeedbackGains, the same objects
the scalar laws of feedback.py use, so the two can only differ in the law's arithmetic, which
the tests hold to 1e-9.
"""

import math
from typing import NamedTuple, TYPE_CHECKING

from auv_fault_recovery.core.control.allocation import PlanarAllocation
from auv_fault_recovery.core.control.strategy import FinalHold, StrategyKind
from auv_fault_recovery.core.sim import horizontal_velocity, RolloutSetup
from auv_fault_recovery.core.sim._open_loop_kernel import SetupCache
import numpy as np

if TYPE_CHECKING:   # annotations only: feedback.py imports the kernel, which imports this
    from auv_fault_recovery.core.control.feedback import FeedbackGains, FeedbackSpec

# Row indices of the per-step reference of a tracked plan, (K, REFERENCE_ROWS, P): P = 1 plan
# for every run, or one per run.
REF_X, REF_Y, REF_VN, REF_VE, REF_HC, REF_HS, REF_R = range(7)
REFERENCE_ROWS = 7


class LawConstants(NamedTuple):
    """The law's constants over one vehicle, fault set and gains (allocation.PlanarAllocation)."""

    mode: int                   # allocation.AllocationMode, as its integer
    heading_controllable: bool
    gains: tuple                # FeedbackGains' values in _law_constants' order
    planar: tuple               # the planar model terms, in _law_constants' order
    columns: np.ndarray         # (m,) controllable horizontal thrusters
    position_map: np.ndarray    # (m, 2)
    along_map: np.ndarray       # (m,)
    heading_map: np.ndarray     # (m,)
    force_lo: np.ndarray        # (m,) thrust limits of the columns
    force_hi: np.ndarray
    column_thrust: np.ndarray   # (m,) max thrust of the columns
    column_reverse_thrust: np.ndarray   # (m,) their thrust at full reverse
    column_lo: np.ndarray       # (m,) command limits of the columns
    column_hi: np.ndarray
    vertical: np.ndarray        # controllable vertical thrusters (the depth hold)


class TaskInputs(NamedTuple):
    """What a call flies: the kind, the goal or hold points, and the tracked plans."""

    kind: int                   # 0 re-allocation, 1 tracking
    z_ref: float
    goal_x: np.ndarray          # (S,)
    goal_y: np.ndarray
    hold_x: np.ndarray          # (S,) where the law goes after a tracked plan
    hold_y: np.ndarray
    plan_dt: float
    reference: np.ndarray       # (K, REFERENCE_ROWS, P)
    feedforward: np.ndarray     # (K, m, P)


class ModelConstants(NamedTuple):
    """The onboard model's constants (_open_loop_kernel.model_constants, the same values)."""

    vertical_gain: np.ndarray   # (n, 3): vertical_hold.vertical_gains
    command_lo: np.ndarray
    command_hi: np.ndarray
    stuck: np.ndarray
    stuck_value: np.ndarray
    thrust_gain: np.ndarray
    reverse_gain: np.ndarray
    lag: float
    allocation_t: np.ndarray
    m_rb: np.ndarray
    added_mass: np.ndarray
    lin: np.ndarray
    quad: np.ndarray
    net_weight: float
    moment_arm: np.ndarray
    kp: float
    kd: float
    attitude_gain: np.ndarray   # (kp_roll, kd_roll, kp_pitch, kd_pitch)
    attitude: bool


class HorizonInputs(NamedTuple):
    """The rollout's step, horizon and the cost's terms (eq. 2)."""

    dt: float
    n_steps: int
    target: np.ndarray
    target_velocity: np.ndarray
    velocity_weight: float
    tolerance: float


class RunInputs(NamedTuple):
    """What differs between the S runs: command noise and the model perturbation."""

    noise: np.ndarray
    has_noise: bool
    thrust_scale: np.ndarray
    added_mass_scale: np.ndarray
    damping_scale: np.ndarray
    current_ned: np.ndarray


class Outputs(NamedTuple):
    """Where the kernel writes: the recorded flight (if record) and the per-run results."""

    record: bool
    recorded_states: np.ndarray
    recorded_commands: np.ndarray
    cost: np.ndarray
    time_to_target: np.ndarray
    final_state: np.ndarray


def _law_constants(alloc: PlanarAllocation, g: 'FeedbackGains') -> LawConstants:
    """Return the kernel arguments of an allocation and gains (feedback._Law's)."""
    d = alloc.direction
    return LawConstants(
        mode=int(alloc.mode),
        heading_controllable=bool(alloc.heading_controllable),
        gains=(g.position_gain, g.velocity_gain, g.max_speed, g.heading_gain,
               g.yaw_rate_gain, g.max_yaw_rate, g.line_of_sight_radius, g.stop_radius,
               g.steer_gain_scale, g.steer_heading_gain, g.steer_max_yaw_rate,
               math.cos(g.steer_align_angle)),
        planar=tuple(float(x) for x in (
            alloc.mass[0], alloc.mass[1], alloc.mass[2], alloc.linear_damping[0],
            alloc.linear_damping[1], alloc.linear_damping[2], alloc.quadratic_damping[0],
            alloc.quadratic_damping[1], alloc.quadratic_damping[2], alloc.stuck_wrench[0],
            alloc.stuck_wrench[1], alloc.stuck_wrench[2], alloc.net_weight,
            alloc.moment_arm[0], alloc.moment_arm[1], d[0], d[1], alloc.along_mass)),
        columns=np.array(alloc.columns, dtype=np.int64),
        position_map=np.ascontiguousarray(alloc.position_map, dtype=float).reshape(-1, 2),
        along_map=np.ascontiguousarray(alloc.along_map, dtype=float),
        heading_map=np.ascontiguousarray(alloc.heading_map, dtype=float),
        force_lo=np.asarray(alloc.force_min, dtype=float),
        force_hi=np.asarray(alloc.force_max, dtype=float),
        column_thrust=np.asarray(alloc.max_thrust, dtype=float),
        column_reverse_thrust=np.asarray(alloc.reverse_thrust, dtype=float),
        column_lo=np.asarray(alloc.command_min, dtype=float),
        column_hi=np.asarray(alloc.command_max, dtype=float),
        vertical=np.array(alloc.vertical, dtype=np.int64),
    )


# The law's constants of the latest (setup, gains): the portfolio and the benchmarks fly one
# setup many times, and building the allocation again (an SVD and pseudo-inverses) cost about
# 5 % of a call of 150 runs of 600 steps (doc/results.md, 18 December).
_law_constants_cache = SetupCache(lambda setup, gains: _law_constants(
    PlanarAllocation(setup.vehicle, setup.faults, gains.rcond), gains))


def law_constants(setup: RolloutSetup, gains: 'FeedbackGains') -> LawConstants:
    """
    Return the kernel arguments of the law over setup's vehicle and faults with these gains.

    The same for both kinds and any goal (the goal and plans are per-call inputs). Built once
    per (setup, gains) (_kernel.SetupCache): callers must not write to them.
    """
    return _law_constants_cache.get(setup, gains)


def plan_rows(constants: LawConstants, spec: 'FeedbackSpec', n_runs: int) -> tuple:
    """Return the tracking inputs (K, REFERENCE_ROWS, P), (K, m, P) and the hold points (S,)."""
    columns = list(constants.columns)
    if spec.kind == StrategyKind.REALLOCATION:
        return np.zeros((0, REFERENCE_ROWS, n_runs)), np.zeros((0, len(columns), n_runs)), \
            np.zeros(n_runs), np.zeros(n_runs)
    reference = np.asarray(spec.reference_states, dtype=float)
    feed = np.asarray(spec.feedforward, dtype=float)
    steps = feed.shape[1]
    states = reference[:, :steps]
    w0, x0, y0, z0 = states[..., 3], states[..., 4], states[..., 5], states[..., 6]
    c = 1.0 - 2.0 * (y0 * y0 + z0 * z0)
    s = 2.0 * (x0 * y0 + z0 * w0)
    norm = np.sqrt(c * c + s * s)
    velocity = horizontal_velocity(states)
    rows = np.stack([states[..., 0], states[..., 1], velocity[..., 0], velocity[..., 1],
                     c / norm, s / norm, states[..., 12]], axis=1)      # (P, 7, K)
    command = np.clip(feed[..., columns], constants.column_lo, constants.column_hi)
    thrust = np.where(command >= 0.0, constants.column_thrust,
                      constants.column_reverse_thrust) * np.abs(command) * command  # (P, K, m)
    # Plans last and contiguous, as the kernel wants them. One plan for every run (P = 1) stays
    # one: the kernel spreads each step over the runs (a copy of (K, 7, S) would be 5 MB).
    rows = rows.transpose(2, 1, 0)
    thrust = thrust.transpose(1, 2, 0)
    if spec.final_hold == FinalHold.GOAL:
        hold_x = np.full(n_runs, spec.goal_xyz[0])
        hold_y = np.full(n_runs, spec.goal_xyz[1])
    else:
        end = np.broadcast_to(reference[:, -1, :2], (n_runs, 2))
        hold_x = np.ascontiguousarray(end[:, 0])
        hold_y = np.ascontiguousarray(end[:, 1])
    return np.ascontiguousarray(rows), np.ascontiguousarray(thrust), hold_x, hold_y
