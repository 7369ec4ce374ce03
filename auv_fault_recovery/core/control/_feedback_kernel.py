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
The compiled batched rollout of the feedback strategies: S closed-loop runs in one call.

Each step: the control law of core.feedback for every run (control_pass: demands, their thrusts
through the reduced allocation, the priority scaling, commands; the depth hold), the command
noise, then the shared passes of _kernel_passes (thruster_pass per thruster, rigid_body_pass).
The law is written here a second time, in scalars over rows of S runs; feedback.py's classes are
the readable version and the oracle (feedback_reference_rollout): tests hold the two to 1e-9.
Per-run state: the held heading of the re-allocation law (held, held_c, held_s rows).
"""

import math
from typing import TYPE_CHECKING

from auv_fault_recovery.core.control._feedback_inputs import HorizonInputs, law_constants, \
    ModelConstants, Outputs, plan_rows, REF_HC, REF_HS, REF_R, REF_VE, REF_VN, REF_X, REF_Y, \
    REFERENCE_ROWS, RunInputs, TaskInputs
from auv_fault_recovery.core.control.allocation import AllocationMode
from auv_fault_recovery.core.control.strategy import StrategyKind
from auv_fault_recovery.core.model import dynamics
from auv_fault_recovery.core.sim import RolloutResult, RolloutSetup
from auv_fault_recovery.core.sim._kernel_passes import cost_pass, FASTMATH, final_velocity_cost
from auv_fault_recovery.core.sim._kernel_passes import ned_velocity
from auv_fault_recovery.core.sim._kernel_passes import noise_pass, PASSES_DIGEST, record_state
from auv_fault_recovery.core.sim._kernel_passes import rigid_body_pass, thruster_pass
from auv_fault_recovery.core.sim._kernel_passes import vertical_hold_pass
from auv_fault_recovery.core.sim._open_loop_kernel import model_constants, perturbation_rows
import numba
import numpy as np

if TYPE_CHECKING:   # annotations only: feedback.py imports this module (no import circle)
    from auv_fault_recovery.core.control.feedback import FeedbackSpec

# The modes as the kernel compares them: plain integers, frozen into the compiled code.
_MODE_NONE = int(AllocationMode.NONE)
_MODE_FULL = int(AllocationMode.FULL)


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH)
def _heading_rows(qw, qx, qy, qz, hc, hs):
    for s in range(qw.shape[0]):
        w0 = qw[s]
        x0 = qx[s]
        y0 = qy[s]
        z0 = qz[s]
        c = 1.0 - 2.0 * (y0 * y0 + z0 * z0)
        sn = 2.0 * (x0 * y0 + z0 * w0)
        norm = math.sqrt(c * c + sn * sn)
        hc[s] = c / norm
        hs[s] = sn / norm


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH)
def _heading_error(ref_c, ref_s, c, s):
    sin_e = ref_s * c - ref_c * s
    cos_e = ref_c * c + ref_s * s
    return sin_e if cos_e >= 0.0 else math.copysign(1.0, sin_e)


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH)
def _body_force(kp, kv, vmax, planar, ex, ey, c, sn, w0, x0, y0, z0, u_s, v_s):
    """
    Return the velocity loop's body force (fx, fy) of one run, and its restoring yaw moment.

    The re-allocation law's shared part: world velocity setpoint kp e capped at vmax, in body
    axes, then M k_v (nu_d - nu) + D(nu_d) nu_d + g(eta) - w_s on X and Y.
    """
    m_x, m_y, m_n, lin_x, lin_y, lin_n, quad_x, quad_y, quad_n, ws_x, ws_y, ws_n, \
        net_weight, arm_x, arm_y, d0, d1, m_d = planar
    distance = math.sqrt(ex * ex + ey * ey)
    k0 = 2.0 * (x0 * z0 - y0 * w0)
    k1 = 2.0 * (y0 * z0 + x0 * w0)
    g_x = -net_weight * k0
    g_y = -net_weight * k1
    g_n = -(arm_x * k1 - arm_y * k0)
    speed = kp * distance
    scale = vmax / speed if speed > vmax else 1.0
    vx = kp * ex * scale
    vy = kp * ey * scale
    u_d = c * vx + sn * vy
    v_d = -sn * vx + c * vy
    fx = m_x * kv * (u_d - u_s) + (lin_x + quad_x * abs(u_d)) * u_d + g_x - ws_x
    fy = m_y * kv * (v_d - v_s) + (lin_y + quad_y * abs(v_d)) * v_d + g_y - ws_y
    return fx, fy, g_n


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH)
def _go_to_point_demands(mode, heading_controllable, gains, planar, goal_x, goal_y,
                         px, py, qw, qx, qy, qz, u, v, r, hc, hs, held, held_c, held_s,
                         dem_a, dem_n):
    """
    Write the re-allocation law's demands of S runs: dem_a, dem_n (S,).

    FULL: the body force (X, Y) in dem_a, dem_n (the yaw demand is _full_heading_demand's);
    AllocationMode.STEERED: the push along d in dem_a, the yaw moment in dem_n.
    One loop per mode, the mode tested outside it: with the test inside, the loop stayed scalar,
    more than twice as slow (doc/results.md, 18 December).
    """
    kp0, kv0, vmax, k_psi, k_r, r_max, los, stop, steer_scale, steer_gain, steer_rate, \
        align = gains
    m_x, m_y, m_n, lin_x, lin_y, lin_n, quad_x, quad_y, quad_n, ws_x, ws_y, ws_n, \
        net_weight, arm_x, arm_y, d0, d1, m_d = planar
    if mode == _MODE_FULL:
        for s in range(px.shape[0]):
            fx, fy, g_n = _body_force(kp0, kv0, vmax, planar, goal_x[s] - px[s],
                                      goal_y[s] - py[s], hc[s], hs[s], qw[s], qx[s], qy[s],
                                      qz[s], u[s], v[s])
            dem_a[s] = fx
            dem_n[s] = fy
        return
    kp = kp0 * steer_scale
    kv = kv0 * steer_scale
    dead_band = m_d * kv * kp * stop
    for s in range(px.shape[0]):
        fx, fy, g_n = _body_force(kp, kv, vmax, planar, goal_x[s] - px[s], goal_y[s] - py[s],
                                  hc[s], hs[s], qw[s], qx[s], qy[s], qz[s], u[s], v[s])
        along = d0 * fx + d1 * fy
        across = d0 * fy - d1 * fx
        force = math.sqrt(along * along + across * across)
        r_d = 0.0
        go = 0.0
        if force > 0.0:
            excess = max(abs(across) - dead_band, 0.0) / force
            sign = 1.0 if along >= 0.0 else -1.0
            r_d = min(max(steer_gain * sign * math.copysign(excess, across), -steer_rate),
                      steer_rate)
            go = max(abs(along) / force - align, 0.0) / (1.0 - align)
        dem_a[s] = along * go
        dem_n[s] = m_n * k_r * (r_d - r[s]) + (lin_n + quad_n * abs(r_d)) * r_d + g_n - ws_n


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH)
def _full_heading_demand(gains, planar, goal_x, goal_y, px, py, qw, qx, qy, qz, r, hc, hs,
                         held, held_c, held_s, dem_n):
    """Write the yaw demand of AllocationMode.FULL with a controllable heading (LOS, then held)."""
    kp0, kv0, vmax, k_psi, k_r, r_max, los, stop, steer_scale, steer_gain, steer_rate, \
        align = gains
    m_x, m_y, m_n, lin_x, lin_y, lin_n, quad_x, quad_y, quad_n, ws_x, ws_y, ws_n, \
        net_weight, arm_x, arm_y, d0, d1, m_d = planar
    for s in range(px.shape[0]):
        c = hc[s]
        sn = hs[s]
        ex = goal_x[s] - px[s]
        ey = goal_y[s] - py[s]
        distance = math.sqrt(ex * ex + ey * ey)
        # The held heading as selects, no branch (the loop stays vectorisable): cleared
        # beyond 2 los, set to the current heading on entering los, LOS bearing when unset.
        holding = (held[s] != 0.0) & (distance <= 2.0 * los)
        entering = (not holding) & (distance <= los)
        ref_c = held_c[s] if holding else c
        ref_s = held_s[s] if holding else sn
        held_c[s] = ref_c
        held_s[s] = ref_s
        holding = holding | entering
        held[s] = 1.0 if holding else 0.0
        ref_c = ref_c if holding else ex / distance
        ref_s = ref_s if holding else ey / distance
        r_d = min(max(k_psi * _heading_error(ref_c, ref_s, c, sn), -r_max), r_max)
        w0 = qw[s]
        x0 = qx[s]
        y0 = qy[s]
        z0 = qz[s]
        k0 = 2.0 * (x0 * z0 - y0 * w0)
        k1 = 2.0 * (y0 * z0 + x0 * w0)
        g_n = -(arm_x * k1 - arm_y * k0)
        dem_n[s] = m_n * k_r * (r_d - r[s]) + (lin_n + quad_n * abs(r_d)) * r_d + g_n - ws_n


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH)
def _tracking_error(gains, planar, ref, s, px, py, qw, qx, qy, qz, u, v, w, r, hc, hs):
    """Return run s's body acceleration demand (a_u, a_v) and yaw moment of the tracking law."""
    kp, kv, vmax, k_psi, k_r, r_max, los, stop, steer_scale, steer_gain, steer_rate, \
        align = gains
    m_n = planar[2]
    c = hc[s]
    sn = hs[s]
    north, east = ned_velocity(qw[s], qx[s], qy[s], qz[s], u[s], v[s], w[s])
    ax = kv * (kp * (ref[REF_X, s] - px[s]) + ref[REF_VN, s] - north)
    ay = kv * (kp * (ref[REF_Y, s] - py[s]) + ref[REF_VE, s] - east)
    a_u = c * ax + sn * ay
    a_v = -sn * ax + c * ay
    moment = m_n * k_r * (k_psi * _heading_error(ref[REF_HC, s], ref[REF_HS, s], c, sn)
                          + ref[REF_R, s] - r[s])
    return a_u, a_v, moment


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH)
def _tracking_demands(mode, gains, planar, ref, px, py, qw, qx, qy, qz, u, v, w, r, hc, hs,
                      dem_x, dem_y, dem_n):
    """
    Write the tracking law's corrections of S runs (ref: (REFERENCE_ROWS, S) at step k).

    One loop per mode, as _go_to_point_demands (the mode tested outside the loop).
    """
    m_x, m_y, m_n, lin_x, lin_y, lin_n, quad_x, quad_y, quad_n, ws_x, ws_y, ws_n, \
        net_weight, arm_x, arm_y, d0, d1, m_d = planar
    if mode == _MODE_FULL:
        for s in range(px.shape[0]):
            a_u, a_v, moment = _tracking_error(gains, planar, ref, s, px, py, qw, qx, qy, qz,
                                               u, v, w, r, hc, hs)
            dem_n[s] = moment
            dem_x[s] = m_x * a_u
            dem_y[s] = m_y * a_v
        return
    for s in range(px.shape[0]):
        a_u, a_v, moment = _tracking_error(gains, planar, ref, s, px, py, qw, qx, qy, qz, u, v,
                                           w, r, hc, hs)
        dem_n[s] = moment
        dem_x[s] = m_d * (d0 * a_u + d1 * a_v)


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH)
def _allocate(mode, columns, position_map, along_map, heading_map, force_lo, force_hi,
              max_thrust, reverse_thrust, command_lo, command_hi, base, dem_x, dem_y, dem_n,
              first, second, scale, commands):
    """
    Turn demands into the columns' commands: priority scaling (allocation.PlanarAllocation).

    base (m, S): the thrust to start from (0, or the feedforward), clipped here to the limits;
    AllocationMode.FULL: first = position_map [dem_x; dem_y], second = heading_map dem_n;
    AllocationMode.STEERED: first = heading_map dem_n, second = along_map dem_x.
    commands (n, S) out: the rows of the columns.
    """
    # Rows indexed in place, never taken as views (see _kernel_passes.thruster_pass).
    n_runs = base.shape[1]
    m = columns.shape[0]
    for j in range(m):
        lo = force_lo[j]
        hi = force_hi[j]
        if mode == _MODE_FULL:
            a0 = position_map[j, 0]
            a1 = position_map[j, 1]
            h = heading_map[j]
            for s in range(n_runs):
                base[j, s] = min(max(base[j, s], lo), hi)
                first[j, s] = a0 * dem_x[s] + a1 * dem_y[s]
                second[j, s] = h * dem_n[s]
        else:
            h = heading_map[j]
            a0 = along_map[j]
            for s in range(n_runs):
                base[j, s] = min(max(base[j, s], lo), hi)
                first[j, s] = h * dem_n[s]
                second[j, s] = a0 * dem_x[s]
    _priority_stage(force_lo, force_hi, base, first, scale)
    _priority_stage(force_lo, force_hi, base, second, scale)
    for j in range(m):
        t = max_thrust[j]
        t_reverse = reverse_thrust[j]
        lo = command_lo[j]
        hi = command_hi[j]
        column = columns[j]
        for s in range(n_runs):
            f = base[j, s]
            c = math.copysign(math.sqrt(abs(f) / (t if f >= 0.0 else t_reverse)), f) \
                if f != 0.0 else 0.0
            commands[column, s] = min(max(c, lo), hi)


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH)
def _priority_stage(force_lo, force_hi, base, step, scale):
    """Add the largest share (at most 1) of step (m, S) to base that keeps base in its limits."""
    n_runs = base.shape[1]
    m = base.shape[0]
    for s in range(n_runs):
        scale[s] = 1.0
    for j in range(m):
        lo = force_lo[j]
        hi = force_hi[j]
        for s in range(n_runs):
            b = base[j, s]
            d = step[j, s]
            limit = (hi - b) / d if d > 0.0 else ((lo - b) / d if d < 0.0 else 1.0)
            scale[s] = min(scale[s], limit)
    for j in range(m):
        for s in range(n_runs):
            base[j, s] += max(scale[s], 0.0) * step[j, s]


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH)
def _plan_step(feedforward, reference, index, base, ref_step):
    """
    Copy step `index` of a plan into rows of S runs.

    feedforward (K, m, P) thrusts and reference (K, REFERENCE_ROWS, P), P = 1 or S; base (m, S)
    and ref_step (REFERENCE_ROWS, S) out.
    """
    n_runs = base.shape[1]
    shared = feedforward.shape[2] == 1
    for j in range(base.shape[0]):
        for s in range(n_runs):
            base[j, s] = feedforward[index, j, 0] if shared else feedforward[index, j, s]
    for i in range(REFERENCE_ROWS):
        for s in range(n_runs):
            ref_step[i, s] = reference[index, i, 0] if shared else reference[index, i, s]


def _build_feedback(passes_digest: int):
    # A closure over the passes' digest, so that numba's cache notices an edit of
    # _kernel_passes.py (see its docstring).

    @numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH)
    def feedback_kernel(start, n_runs, law, task, model, horizon, runs, out):
        # The arguments are the named tuples below (LawConstants, TaskInputs, ModelConstants,
        # HorizonInputs, RunInputs, Outputs); unpacked here, so the body reads as the law.
        mode, heading_controllable, gains, planar = law.mode, law.heading_controllable, \
            law.gains, law.planar
        columns, position_map, along_map, heading_map = law.columns, law.position_map, \
            law.along_map, law.heading_map
        force_lo, force_hi, column_thrust = law.force_lo, law.force_hi, law.column_thrust
        column_reverse_thrust = law.column_reverse_thrust
        column_lo, column_hi, vertical = law.column_lo, law.column_hi, law.vertical
        kind, z_ref, plan_dt = task.kind, task.z_ref, task.plan_dt
        goal_x, goal_y, hold_x, hold_y = task.goal_x, task.goal_y, task.hold_x, task.hold_y
        reference, feedforward = task.reference, task.feedforward
        vertical_gain, command_lo, command_hi = model.vertical_gain, model.command_lo, \
            model.command_hi
        stuck, stuck_value, thrust_gain, lag = model.stuck, model.stuck_value, \
            model.thrust_gain, model.lag
        reverse_gain = model.reverse_gain
        allocation_t, m_rb, added_mass = model.allocation_t, model.m_rb, model.added_mass
        lin, quad, net_weight, moment_arm = model.lin, model.quad, model.net_weight, \
            model.moment_arm
        kp, kd, attitude_gain, attitude = model.kp, model.kd, model.attitude_gain, \
            model.attitude
        dt, n_steps, target, target_velocity = horizon.dt, horizon.n_steps, horizon.target, \
            horizon.target_velocity
        velocity_weight, tolerance = horizon.velocity_weight, horizon.tolerance
        noise, has_noise, thrust_scale = runs.noise, runs.has_noise, runs.thrust_scale
        added_mass_scale, damping_scale, current_ned = runs.added_mass_scale, \
            runs.damping_scale, runs.current_ned
        record, recorded_states, recorded_commands = out.record, out.recorded_states, \
            out.recorded_commands
        out_cost, out_time, out_final = out.cost, out.time_to_target, out.final_state
        if passes_digest == 0:        # never: keeps the digest in the closure (cache key)
            return
        n_thrusters = command_lo.shape[0]
        m = columns.shape[0]
        px = np.full(n_runs, start[0])
        py = np.full(n_runs, start[1])
        pz = np.full(n_runs, start[2])
        qw = np.full(n_runs, start[3])
        qx = np.full(n_runs, start[4])
        qy = np.full(n_runs, start[5])
        qz = np.full(n_runs, start[6])
        u = np.full(n_runs, start[7])
        v = np.full(n_runs, start[8])
        w = np.full(n_runs, start[9])
        p = np.full(n_runs, start[10])
        q = np.full(n_runs, start[11])
        r = np.full(n_runs, start[12])
        rotors = np.empty((n_thrusters, n_runs))
        for j in range(n_thrusters):
            rotors[j, :] = start[13 + j]
        current_n = np.ascontiguousarray(current_ned[0])
        current_e = np.ascontiguousarray(current_ned[1])
        current_d = np.ascontiguousarray(current_ned[2])
        commands = np.zeros((n_thrusters, n_runs))
        thrust = np.empty(n_runs)
        tau = np.empty((6, n_runs))
        cost = np.zeros(n_runs)
        time_hit = np.full(n_runs, np.inf)
        hc = np.empty(n_runs)
        hs = np.empty(n_runs)
        held = np.zeros(n_runs)
        held_c = np.zeros(n_runs)
        held_s = np.zeros(n_runs)
        dem_x = np.zeros(n_runs)
        dem_y = np.zeros(n_runs)
        dem_n = np.zeros(n_runs)
        base = np.zeros((m, n_runs))
        first = np.zeros((m, n_runs))
        second = np.zeros((m, n_runs))
        scale = np.empty(n_runs)
        ref_step = np.zeros((REFERENCE_ROWS, n_runs))
        plan_steps = feedforward.shape[0]
        tx, ty = target[0], target[1]
        # The point the law goes to after the plan: the goal (re-allocation), the hold point.
        gx = goal_x if kind == 0 else hold_x
        gy = goal_y if kind == 0 else hold_y

        for k in range(n_steps):
            t_k = k * dt
            cost_pass(px, py, tx, ty, dt, tolerance, t_k, cost, time_hit)
            if record:
                record_state(recorded_states, k, px, py, pz, qw, qx, qy, qz, u, v, w, p, q, r,
                             rotors)
            # The control law: horizontal columns, then the depth hold, 0 elsewhere. Arrays are
            # written in loops, not through slices (a slice is a view, see thruster_pass).
            for j in range(n_thrusters):
                for s in range(n_runs):
                    commands[j, s] = 0.0
            if mode != _MODE_NONE:
                _heading_rows(qw, qx, qy, qz, hc, hs)
            index = plan_steps
            if kind == 1:
                index = int(math.floor(t_k / plan_dt + 1e-6))
            if index < plan_steps:
                _plan_step(feedforward, reference, index, base, ref_step)
            if mode != _MODE_NONE:
                if index < plan_steps:
                    _tracking_demands(mode, gains, planar, ref_step, px, py, qw, qx,
                                      qy, qz, u, v, w, r, hc, hs, dem_x, dem_y, dem_n)
                else:
                    for j in range(m):
                        for s in range(n_runs):
                            base[j, s] = 0.0
                    if mode == _MODE_FULL:
                        _go_to_point_demands(mode, heading_controllable, gains, planar, gx, gy,
                                             px, py, qw, qx, qy, qz, u, v, r, hc, hs, held,
                                             held_c, held_s, dem_x, dem_y)
                        if heading_controllable:
                            _full_heading_demand(gains, planar, gx, gy, px, py, qw, qx, qy,
                                                 qz, r, hc, hs, held, held_c, held_s, dem_n)
                        else:
                            for s in range(n_runs):
                                dem_n[s] = 0.0
                    else:
                        _go_to_point_demands(mode, heading_controllable, gains, planar, gx, gy,
                                             px, py, qw, qx, qy, qz, u, v, r, hc, hs, held,
                                             held_c, held_s, dem_x, dem_n)
                _allocate(mode, columns, position_map, along_map, heading_map, force_lo,
                          force_hi, column_thrust, column_reverse_thrust, column_lo, column_hi,
                          base, dem_x, dem_y, dem_n, first, second, scale, commands)
            elif index < plan_steps:
                _allocate(mode, columns, position_map, along_map, heading_map, force_lo,
                          force_hi, column_thrust, column_reverse_thrust, column_lo, column_hi,
                          base, dem_x, dem_y, dem_n, first, second, scale, commands)
            for i in range(vertical.shape[0]):
                j = vertical[i]
                vertical_hold_pass(j, vertical_gain, kp, kd, attitude_gain, attitude, z_ref, pz,
                                   w, qw, qx, qy, qz, p, q, commands)
            for i in range(6):
                for s in range(n_runs):
                    tau[i, s] = 0.0
            if has_noise:
                noise_pass(noise, k, commands)
            for j in range(n_thrusters):
                thruster_pass(commands, j, command_lo[j], command_hi[j], stuck[j],
                              stuck_value[j], thrust_gain[j], reverse_gain[j], thrust_scale, lag,
                              allocation_t, rotors, thrust, tau)
                if record:
                    for s in range(n_runs):
                        recorded_commands[s, k, j] = commands[j, s]
            rigid_body_pass(dt, m_rb, added_mass, lin, quad, net_weight, moment_arm,
                            added_mass_scale, damping_scale, current_n, current_e, current_d,
                            tau, px, py, pz, qw, qx, qy, qz, u, v, w, p, q, r)

        cost_pass(px, py, tx, ty, 0.0, tolerance, n_steps * dt, cost, time_hit)
        final_velocity_cost(qw, qx, qy, qz, u, v, w, target_velocity, velocity_weight, cost,
                            out_cost)
        for s in range(n_runs):
            out_time[s] = time_hit[s]
        if record:
            record_state(recorded_states, n_steps, px, py, pz, qw, qx, qy, qz, u, v, w, p, q,
                         r, rotors)
        record_state(out_final.reshape((n_runs, 1, out_final.shape[1])), 0, px, py, pz,
                     qw, qx, qy, qz, u, v, w, p, q, r, rotors)

    return feedback_kernel


_feedback = _build_feedback(PASSES_DIGEST)


def run(setup: RolloutSetup, spec: 'FeedbackSpec', n_runs: int,
        noise: np.ndarray | None, perturbation, record: bool) -> RolloutResult:
    """Run the kernel for S runs of one strategy; see feedback.batched_feedback_rollout."""
    n = setup.vehicle.thruster_count
    # The allocation and gains are the same for both kinds (the re-allocation law's), built
    # without the tracking law's per-plan work.
    constants = law_constants(setup, spec.gains)
    reference, feed, hold_x, hold_y = plan_rows(constants, spec, n_runs)
    if noise is None:
        noise_rows = np.zeros((1, 1, 1))
    else:
        noise_rows = np.ascontiguousarray(noise, dtype=float)
    size = dynamics.state_size(n)
    if record:
        states = np.empty((n_runs, setup.steps + 1, size))
        commands = np.empty((n_runs, setup.steps, n))
    else:
        states = np.empty((1, 1, 1))
        commands = np.empty((1, 1, 1))
    cost = np.empty(n_runs)
    time_to_target = np.empty(n_runs)
    final = np.empty((n_runs, size))
    c = model_constants(setup)
    rows = perturbation_rows(setup, perturbation, n_runs)
    goal_x = np.full(n_runs, spec.goal_xyz[0])
    goal_y = np.full(n_runs, spec.goal_xyz[1])
    kind = 0 if spec.kind == StrategyKind.REALLOCATION else 1
    task = TaskInputs(kind, float(spec.z_ref), goal_x, goal_y, hold_x, hold_y,
                      float(spec.dt or setup.dt), reference, feed)
    model = ModelConstants(*(c[name] for name in ModelConstants._fields))
    horizon = HorizonInputs(setup.dt, setup.steps, np.array(setup.target),
                            np.array(setup.target_velocity), setup.velocity_weight,
                            setup.tolerance)
    runs = RunInputs(noise_rows, noise is not None, rows['thrust_scale'],
                     rows['added_mass_scale'], rows['damping_scale'], rows['current_ned'])
    _feedback(np.array(setup.start), n_runs, constants, task, model, horizon, runs,
              Outputs(record, states, commands, cost, time_to_target, final))
    return RolloutResult(cost=cost, time_to_target=time_to_target, final_state=final,
                         states=states if record else None,
                         commands=commands if record else None)
