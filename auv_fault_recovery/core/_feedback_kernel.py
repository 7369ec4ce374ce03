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

from auv_fault_recovery.core import dynamics
from auv_fault_recovery.core import feedback
from auv_fault_recovery.core._kernel import model_constants, perturbation_rows, SetupCache
from auv_fault_recovery.core._kernel_passes import cost_pass, FASTMATH, final_velocity_cost
from auv_fault_recovery.core._kernel_passes import ned_velocity
from auv_fault_recovery.core._kernel_passes import noise_pass, PASSES_DIGEST, record_state
from auv_fault_recovery.core._kernel_passes import rigid_body_pass, thruster_pass
from auv_fault_recovery.core.rollout import horizontal_velocity, RolloutResult, RolloutSetup
import numba
import numpy as np

# Row indices of the per-step reference of a tracked plan, (K, REFERENCE_ROWS, P): P = 1 plan
# for every run, or one per run.
REF_X, REF_Y, REF_VN, REF_VE, REF_HC, REF_HS, REF_R = range(7)
REFERENCE_ROWS = 7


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

    MODE_FULL: the body force (X, Y) in dem_a, dem_n (the yaw demand is _full_heading_demand's);
    MODE_STEERED: the push along d in dem_a, the yaw moment in dem_n.
    One loop per mode, the mode tested outside it: with the test inside, the loop stayed scalar
    (6.6 ns per run-step for MODE_FULL against 2.8 ns, measured 18 December 2026).
    """
    kp0, kv0, vmax, k_psi, k_r, r_max, los, stop, steer_scale, steer_gain, steer_rate, \
        align = gains
    m_x, m_y, m_n, lin_x, lin_y, lin_n, quad_x, quad_y, quad_n, ws_x, ws_y, ws_n, \
        net_weight, arm_x, arm_y, d0, d1, m_d = planar
    if mode == feedback.MODE_FULL:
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
    """Write the yaw demand of MODE_FULL with a controllable heading (LOS, then held)."""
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
    if mode == feedback.MODE_FULL:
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
              max_thrust, command_lo, command_hi, base, dem_x, dem_y, dem_n, first, second,
              scale, commands):
    """
    Turn demands into the columns' commands: priority scaling (feedback.PlanarAllocation).

    base (m, S): the thrust to start from (0, or the feedforward), clipped here to the limits;
    MODE_FULL: first = position_map [dem_x; dem_y], second = heading_map dem_n;
    MODE_STEERED: first = heading_map dem_n, second = along_map dem_x.
    commands (n, S) out: the rows of the columns.
    """
    # Rows indexed in place, never taken as views (see _kernel_passes.thruster_pass).
    n_runs = base.shape[1]
    m = columns.shape[0]
    for j in range(m):
        lo = force_lo[j]
        hi = force_hi[j]
        if mode == feedback.MODE_FULL:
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
        lo = command_lo[j]
        hi = command_hi[j]
        column = columns[j]
        for s in range(n_runs):
            f = base[j, s]
            c = math.copysign(math.sqrt(abs(f) / t), f) if f != 0.0 else 0.0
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
    def feedback_kernel(start, n_runs, kind, mode, heading_controllable, gains, planar,
                        columns, position_map, along_map, heading_map, force_lo, force_hi,
                        column_thrust, column_lo, column_hi, vertical, depth_sign, z_ref,
                        goal_x, goal_y, hold_x, hold_y, plan_dt, reference, feedforward,
                        command_lo, command_hi, stuck, stuck_value, thrust_gain, lag,
                        allocation_t, m_rb, added_mass, lin, quad, net_weight, moment_arm, kp,
                        kd, dt, n_steps, target, target_velocity, velocity_weight, tolerance,
                        noise, has_noise, thrust_scale, added_mass_scale, damping_scale,
                        current_ned, record, recorded_states, recorded_commands, out_cost,
                        out_time, out_final):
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
            if mode != feedback.MODE_NONE:
                _heading_rows(qw, qx, qy, qz, hc, hs)
            index = plan_steps
            if kind == 1:
                index = int(math.floor(t_k / plan_dt + 1e-6))
            if index < plan_steps:
                _plan_step(feedforward, reference, index, base, ref_step)
            if mode != feedback.MODE_NONE:
                if index < plan_steps:
                    _tracking_demands(mode, gains, planar, ref_step, px, py, qw, qx,
                                      qy, qz, u, v, w, r, hc, hs, dem_x, dem_y, dem_n)
                else:
                    for j in range(m):
                        for s in range(n_runs):
                            base[j, s] = 0.0
                    if mode == feedback.MODE_FULL:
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
                          force_hi, column_thrust, column_lo, column_hi, base, dem_x, dem_y,
                          dem_n, first, second, scale, commands)
            elif index < plan_steps:
                _allocate(mode, columns, position_map, along_map, heading_map, force_lo,
                          force_hi, column_thrust, column_lo, column_hi, base, dem_x, dem_y,
                          dem_n, first, second, scale, commands)
            for i in range(vertical.shape[0]):
                j = vertical[i]
                sign = depth_sign[j]
                for s in range(n_runs):
                    commands[j, s] = sign * (-kp * (pz[s] - z_ref) - kd * w[s])
            for i in range(6):
                for s in range(n_runs):
                    tau[i, s] = 0.0
            if has_noise:
                noise_pass(noise, k, commands)
            for j in range(n_thrusters):
                thruster_pass(commands, j, command_lo[j], command_hi[j], stuck[j],
                              stuck_value[j], thrust_gain[j], thrust_scale, lag, allocation_t,
                              rotors, thrust, tau)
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


def _law_constants(alloc: 'feedback.PlanarAllocation', g: 'feedback.FeedbackGains') -> dict:
    """Return the kernel arguments of an allocation and gains (feedback._Law's)."""
    d = alloc.direction
    return {
        'mode': int(alloc.mode),
        'heading_controllable': bool(alloc.heading_controllable),
        'gains': (g.position_gain, g.velocity_gain, g.max_speed, g.heading_gain,
                  g.yaw_rate_gain, g.max_yaw_rate, g.line_of_sight_radius, g.stop_radius,
                  g.steer_gain_scale, g.steer_heading_gain, g.steer_max_yaw_rate,
                  math.cos(g.steer_align_angle)),
        'planar': tuple(float(x) for x in (
            alloc.mass[0], alloc.mass[1], alloc.mass[2], alloc.linear_damping[0],
            alloc.linear_damping[1], alloc.linear_damping[2], alloc.quadratic_damping[0],
            alloc.quadratic_damping[1], alloc.quadratic_damping[2], alloc.stuck_wrench[0],
            alloc.stuck_wrench[1], alloc.stuck_wrench[2], alloc.net_weight,
            alloc.moment_arm[0], alloc.moment_arm[1], d[0], d[1], alloc.along_mass)),
        'columns': np.array(alloc.columns, dtype=np.int64),
        'position_map': np.ascontiguousarray(alloc.position_map, dtype=float).reshape(-1, 2),
        'along_map': np.ascontiguousarray(alloc.along_map, dtype=float),
        'heading_map': np.ascontiguousarray(alloc.heading_map, dtype=float),
        'force_lo': np.asarray(alloc.force_min, dtype=float),
        'force_hi': np.asarray(alloc.force_max, dtype=float),
        'column_thrust': np.asarray(alloc.max_thrust, dtype=float),
        'column_lo': np.asarray(alloc.command_min, dtype=float),
        'column_hi': np.asarray(alloc.command_max, dtype=float),
        'vertical': np.array(alloc.vertical, dtype=np.int64),
    }


# The law's constants of the latest (setup, gains): the portfolio and the benchmarks fly one
# setup many times, and building the allocation again (an SVD and pseudo-inverses) cost 0.23 ms
# of Python per call, 5 % of a call of 150 runs of 600 steps (measured 18 December 2026).
_law_constants_cache = SetupCache(lambda setup, gains: _law_constants(
    feedback.PlanarAllocation(setup.vehicle, setup.faults, gains.rcond), gains))


def law_constants(setup: RolloutSetup, gains: 'feedback.FeedbackGains') -> dict:
    """
    Return the kernel arguments of the law over setup's vehicle and faults with these gains.

    The same for both kinds and any goal (the goal and plans are per-call inputs). Built once
    per (setup, gains) (_kernel.SetupCache): callers must not write to them.
    """
    return _law_constants_cache.get(setup, gains)


def _plan_rows(constants: dict, spec: 'feedback.FeedbackSpec', n_runs: int) -> tuple:
    """Return the tracking inputs (K, REFERENCE_ROWS, P), (K, m, P) and the hold points (S,)."""
    columns = list(constants['columns'])
    if spec.kind == 'reallocation':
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
    command = np.clip(feed[..., columns], constants['column_lo'], constants['column_hi'])
    thrust = constants['column_thrust'] * np.abs(command) * command              # (P, K, m)
    # Plans last and contiguous, as the kernel wants them. One plan for every run (P = 1) stays
    # one: the kernel spreads each step over the runs (a copy of (K, 7, S) would be 5 MB).
    rows = rows.transpose(2, 1, 0)
    thrust = thrust.transpose(1, 2, 0)
    if spec.final_hold == 'goal':
        hold_x = np.full(n_runs, spec.goal_xyz[0])
        hold_y = np.full(n_runs, spec.goal_xyz[1])
    else:
        end = np.broadcast_to(reference[:, -1, :2], (n_runs, 2))
        hold_x = np.ascontiguousarray(end[:, 0])
        hold_y = np.ascontiguousarray(end[:, 1])
    return np.ascontiguousarray(rows), np.ascontiguousarray(thrust), hold_x, hold_y


def run(setup: RolloutSetup, spec: 'feedback.FeedbackSpec', n_runs: int,
        noise: np.ndarray | None, perturbation, record: bool) -> RolloutResult:
    """Run the kernel for S runs of one strategy; see feedback.batched_feedback_rollout."""
    n = setup.vehicle.thruster_count
    # The allocation and gains are the same for both kinds (the re-allocation law's), built
    # without the tracking law's per-plan work.
    constants = law_constants(setup, spec.gains)
    reference, feed, hold_x, hold_y = _plan_rows(constants, spec, n_runs)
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
    _feedback(np.array(setup.start), n_runs, 0 if spec.kind == 'reallocation' else 1,
              constants['mode'], constants['heading_controllable'], constants['gains'],
              constants['planar'], constants['columns'], constants['position_map'],
              constants['along_map'], constants['heading_map'], constants['force_lo'],
              constants['force_hi'], constants['column_thrust'], constants['column_lo'],
              constants['column_hi'], constants['vertical'], c['depth_sign'], float(spec.z_ref),
              goal_x, goal_y, hold_x, hold_y, float(spec.dt or setup.dt), reference, feed,
              c['command_lo'], c['command_hi'], c['stuck'], c['stuck_value'], c['thrust_gain'],
              c['lag'], c['allocation_t'], c['m_rb'], c['added_mass'], c['lin'], c['quad'],
              c['net_weight'], c['moment_arm'], c['kp'], c['kd'], setup.dt, setup.steps,
              np.array(setup.target), np.array(setup.target_velocity), setup.velocity_weight,
              setup.tolerance, noise_rows, noise is not None, rows['thrust_scale'],
              rows['added_mass_scale'], rows['damping_scale'], rows['current_ned'], record,
              states, commands, cost, time_to_target, final)
    return RolloutResult(cost=cost, time_to_target=time_to_target, final_state=final,
                         states=states if record else None,
                         commands=commands if record else None)
