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
The compiled batched rollout: S policies over K steps in one call, GIL released.

The layout is structure-of-arrays: every state component is a row of S candidates, and each
step is a sequence of passes over those rows, so that the inner loops run over candidates with
no inner loop of their own and the compiler vectorises them. The model's constant matrices are
passed as tuples, so their entries are loop-invariant scalars. The physics is exactly that of
rollout.simulate_step (tests hold the two to 1e-9); read that one first.
"""

import math

from auv_fault_recovery.core import dynamics
from auv_fault_recovery.core.rollout import ROLE_DEPTH_HOLD, ROLE_DRIVEN, RolloutResult, \
    RolloutSetup
import llvmlite.binding
import numba
import numpy as np

# LLVM's loop vectoriser gives up on a loop that needs more run-time alias checks than
# -vectorize-memory-check-threshold (128). The dynamics pass below reads and writes the 13 state
# rows, separate arrays that numba cannot mark noalias, so it needs about 150 pairwise checks:
# it stayed scalar, at 21 M candidate-steps/s on this machine, against 55 M/s vectorised (AVX2,
# 4 lanes). The checks run once per pass, not per candidate. The option is process-wide, only
# lets LLVM vectorise more loops, and acts when a function compiles (a kernel loaded from the
# numba cache keeps the code it was built with; editing this file invalidates that cache).
llvmlite.binding.set_option('', '-vectorize-memory-check-threshold=512')

# Fast-math without 'nnan' and 'ninf': an infinite time to target is meaningful here.
_FASTMATH = {'contract', 'arcp', 'nsz', 'reassoc', 'afn'}


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=_FASTMATH)
def _rollout(start, thetas_t, features, roles, param_offset, depth_sign, command_lo, command_hi,
             stuck, stuck_value, thrust_gain, lag, allocation, m, lin, quad,
             net_weight, moment_arm, kp, kd, dt, target, target_velocity, velocity_weight,
             tolerance, noise, has_noise, record, recorded_states, recorded_commands,
             out_cost, out_time, out_final):
    n_candidates = thetas_t.shape[1]
    n_steps = features.shape[0]
    n_thrusters = roles.shape[0]
    n_features = features.shape[1]
    px = np.full(n_candidates, start[0])
    py = np.full(n_candidates, start[1])
    pz = np.full(n_candidates, start[2])
    qw = np.full(n_candidates, start[3])
    qx = np.full(n_candidates, start[4])
    qy = np.full(n_candidates, start[5])
    qz = np.full(n_candidates, start[6])
    u = np.full(n_candidates, start[7])
    v = np.full(n_candidates, start[8])
    w = np.full(n_candidates, start[9])
    p = np.full(n_candidates, start[10])
    q = np.full(n_candidates, start[11])
    r = np.full(n_candidates, start[12])
    rotors = np.empty((n_thrusters, n_candidates))
    for j in range(n_thrusters):
        rotors[j, :] = start[13 + j]
    command = np.empty(n_candidates)
    thrust = np.empty(n_candidates)
    tau = np.empty((6, n_candidates))
    cost = np.zeros(n_candidates)
    time_hit = np.full(n_candidates, np.inf)
    z_ref = start[2]
    tx, ty = target[0], target[1]
    wx, wy, wz = moment_arm[0], moment_arm[1], moment_arm[2]
    # E = M12, the coupling block of the (symmetric) mass matrix.
    e00, e01, e02 = m[3], m[4], m[5]
    e10, e11, e12 = m[9], m[10], m[11]
    e20, e21, e22 = m[15], m[16], m[17]

    for k in range(n_steps):
        t_k = k * dt
        # Cost and time to target on the state before the step.
        for s in range(n_candidates):
            dx = px[s] - tx
            dy = py[s] - ty
            d = math.sqrt(dx * dx + dy * dy)
            cost[s] += d * dt
            time_hit[s] = t_k if (d <= tolerance and time_hit[s] > t_k) else time_hit[s]
        if record:
            _record_state(recorded_states, k, px, py, pz, qw, qx, qy, qz, u, v, w, p, q, r,
                          rotors)
        tau[:, :] = 0.0
        # Thrusters: command, noise, saturation, faults, lag, thrust, wrench.
        for j in range(n_thrusters):
            if roles[j] == ROLE_DRIVEN:
                offset = param_offset[j]
                command[:] = 0.0
                for i in range(n_features):
                    phi = features[k, i]
                    row = thetas_t[offset + i]
                    for s in range(n_candidates):
                        command[s] += row[s] * phi
            elif roles[j] == ROLE_DEPTH_HOLD:
                sign = depth_sign[j]
                for s in range(n_candidates):
                    command[s] = sign * (-kp * (pz[s] - z_ref) - kd * w[s])
            else:
                command[:] = 0.0
            if has_noise:
                noise_row = noise[k, j]
                for s in range(n_candidates):
                    command[s] += noise_row[s]
            lo = command_lo[j]
            hi = command_hi[j]
            if stuck[j]:
                command[:] = stuck_value[j]
                lo = stuck_value[j]
                hi = stuck_value[j]
            gain = thrust_gain[j]
            rotor = rotors[j]
            for s in range(n_candidates):
                c = min(max(command[s], lo), hi)
                command[s] = c
                speed = rotor[s] + lag * (c - rotor[s])
                rotor[s] = speed
                thrust[s] = gain * abs(speed) * speed
            if record:
                for s in range(n_candidates):
                    recorded_commands[s, k, j] = command[s]
            for axis in range(6):
                b = allocation[axis, j]
                if b != 0.0:
                    row = tau[axis]
                    for s in range(n_candidates):
                        row[s] += b * thrust[s]
        # Rigid-body dynamics, semi-implicit Euler.
        for s in range(n_candidates):
            uu = u[s]
            vv = v[s]
            ww = w[s]
            pp = p[s]
            qq = q[s]
            rr = r[s]
            # M nu: a = M11 nu1 + M12 nu2, b = M21 nu1 + M22 nu2.
            a0 = m[0] * uu + m[1] * vv + m[2] * ww + m[3] * pp + m[4] * qq + m[5] * rr
            a1 = m[6] * uu + m[7] * vv + m[8] * ww + m[9] * pp + m[10] * qq + m[11] * rr
            a2 = m[12] * uu + m[13] * vv + m[14] * ww + m[15] * pp + m[16] * qq + m[17] * rr
            b0 = m[18] * uu + m[19] * vv + m[20] * ww + m[21] * pp + m[22] * qq + m[23] * rr
            b1 = m[24] * uu + m[25] * vv + m[26] * ww + m[27] * pp + m[28] * qq + m[29] * rr
            b2 = m[30] * uu + m[31] * vv + m[32] * ww + m[33] * pp + m[34] * qq + m[35] * rr
            # C(nu) nu = [nu2 x a; nu1 x a + nu2 x b].
            c0 = qq * a2 - rr * a1
            c1 = rr * a0 - pp * a2
            c2 = pp * a1 - qq * a0
            c3 = vv * a2 - ww * a1 + qq * b2 - rr * b1
            c4 = ww * a0 - uu * a2 + rr * b0 - pp * b2
            c5 = uu * a1 - vv * a0 + pp * b1 - qq * b0
            # g(eta) from k = R^T e_z, the down direction in the body frame.
            w0 = qw[s]
            x0 = qx[s]
            y0 = qy[s]
            z0 = qz[s]
            k0 = 2.0 * (x0 * z0 - y0 * w0)
            k1 = 2.0 * (y0 * z0 + x0 * w0)
            k2 = 1.0 - 2.0 * (x0 * x0 + y0 * y0)
            # Damping coefficients at nu_k, taken implicitly (dynamics.velocity_step).
            l0 = m[0] + dt * (lin[0] + quad[0] * abs(uu))
            l1 = m[7] + dt * (lin[1] + quad[1] * abs(vv))
            l2 = m[14] + dt * (lin[2] + quad[2] * abs(ww))
            g00 = m[21] + dt * (lin[3] + quad[3] * abs(pp))
            g11 = m[28] + dt * (lin[4] + quad[4] * abs(qq))
            g22 = m[35] + dt * (lin[5] + quad[5] * abs(rr))
            # Right-hand side M nu_k + dt (tau - C nu_k - g).
            rhs0 = a0 + dt * (tau[0, s] - c0 + net_weight * k0)
            rhs1 = a1 + dt * (tau[1, s] - c1 + net_weight * k1)
            rhs2 = a2 + dt * (tau[2, s] - c2 + net_weight * k2)
            rhs3 = b0 + dt * (tau[3, s] - c3 + wy * k2 - wz * k1)
            rhs4 = b1 + dt * (tau[4, s] - c4 + wz * k0 - wx * k2)
            rhs5 = b2 + dt * (tau[5, s] - c5 + wx * k1 - wy * k0)
            # Solve [[L, E], [E^T, G]] nu = y with L diagonal (M11 is: diagonal added mass)
            # through the Schur complement S = G - E^T L^-1 E, a symmetric 3 x 3.
            i0 = 1.0 / l0
            i1 = 1.0 / l1
            i2 = 1.0 / l2
            s00 = g00 - (e00 * e00 * i0 + e10 * e10 * i1 + e20 * e20 * i2)
            s11 = g11 - (e01 * e01 * i0 + e11 * e11 * i1 + e21 * e21 * i2)
            s22 = g22 - (e02 * e02 * i0 + e12 * e12 * i1 + e22 * e22 * i2)
            s01 = m[22] - (e00 * e01 * i0 + e10 * e11 * i1 + e20 * e21 * i2)
            s02 = m[23] - (e00 * e02 * i0 + e10 * e12 * i1 + e20 * e22 * i2)
            s12 = m[29] - (e01 * e02 * i0 + e11 * e12 * i1 + e21 * e22 * i2)
            lz0 = rhs0 * i0
            lz1 = rhs1 * i1
            lz2 = rhs2 * i2
            h0 = rhs3 - (e00 * lz0 + e10 * lz1 + e20 * lz2)
            h1 = rhs4 - (e01 * lz0 + e11 * lz1 + e21 * lz2)
            h2 = rhs5 - (e02 * lz0 + e12 * lz1 + e22 * lz2)
            a00 = s11 * s22 - s12 * s12
            a01 = s02 * s12 - s01 * s22
            a02 = s01 * s12 - s02 * s11
            a11 = s00 * s22 - s02 * s02
            a12 = s01 * s02 - s00 * s12
            a22 = s00 * s11 - s01 * s01
            inv_det = 1.0 / (s00 * a00 + s01 * a01 + s02 * a02)
            pp = (a00 * h0 + a01 * h1 + a02 * h2) * inv_det
            qq = (a01 * h0 + a11 * h1 + a12 * h2) * inv_det
            rr = (a02 * h0 + a12 * h1 + a22 * h2) * inv_det
            uu = (rhs0 - (e00 * pp + e01 * qq + e02 * rr)) * i0
            vv = (rhs1 - (e10 * pp + e11 * qq + e12 * rr)) * i1
            ww = (rhs2 - (e20 * pp + e21 * qq + e22 * rr)) * i2
            u[s] = uu
            v[s] = vv
            w[s] = ww
            p[s] = pp
            q[s] = qq
            r[s] = rr
            # Position: p += dt R(q) nu1.
            px[s] += dt * ((1.0 - 2.0 * (y0 * y0 + z0 * z0)) * uu
                           + 2.0 * (x0 * y0 - z0 * w0) * vv + 2.0 * (x0 * z0 + y0 * w0) * ww)
            py[s] += dt * (2.0 * (x0 * y0 + z0 * w0) * uu
                           + (1.0 - 2.0 * (x0 * x0 + z0 * z0)) * vv
                           + 2.0 * (y0 * z0 - x0 * w0) * ww)
            pz[s] += dt * (k0 * uu + k1 * vv + k2 * ww)
            # Attitude: q += dt 1/2 T(q) omega, renormalised.
            h = 0.5 * dt
            w1 = w0 + h * (-x0 * pp - y0 * qq - z0 * rr)
            x1 = x0 + h * (w0 * pp - z0 * qq + y0 * rr)
            y1 = y0 + h * (z0 * pp + w0 * qq - x0 * rr)
            z1 = z0 + h * (-y0 * pp + x0 * qq + w0 * rr)
            scale = 1.0 / math.sqrt(w1 * w1 + x1 * x1 + y1 * y1 + z1 * z1)
            qw[s] = w1 * scale
            qx[s] = x1 * scale
            qy[s] = y1 * scale
            qz[s] = z1 * scale

    t_end = n_steps * dt
    for s in range(n_candidates):
        dx = px[s] - tx
        dy = py[s] - ty
        d = math.sqrt(dx * dx + dy * dy)
        time_hit[s] = t_end if (d <= tolerance and time_hit[s] > t_end) else time_hit[s]
        w0 = qw[s]
        x0 = qx[s]
        y0 = qy[s]
        z0 = qz[s]
        north = ((1.0 - 2.0 * (y0 * y0 + z0 * z0)) * u[s] + 2.0 * (x0 * y0 - z0 * w0) * v[s]
                 + 2.0 * (x0 * z0 + y0 * w0) * w[s])
        east = (2.0 * (x0 * y0 + z0 * w0) * u[s] + (1.0 - 2.0 * (x0 * x0 + z0 * z0)) * v[s]
                + 2.0 * (y0 * z0 - x0 * w0) * w[s])
        ex = north - target_velocity[0]
        ey = east - target_velocity[1]
        out_cost[s] = cost[s] + velocity_weight * math.sqrt(ex * ex + ey * ey)
        out_time[s] = time_hit[s]
    if record:
        _record_state(recorded_states, n_steps, px, py, pz, qw, qx, qy, qz, u, v, w, p, q, r,
                      rotors)
    for s in range(n_candidates):
        out_final[s, 0] = px[s]
        out_final[s, 1] = py[s]
        out_final[s, 2] = pz[s]
        out_final[s, 3] = qw[s]
        out_final[s, 4] = qx[s]
        out_final[s, 5] = qy[s]
        out_final[s, 6] = qz[s]
        out_final[s, 7] = u[s]
        out_final[s, 8] = v[s]
        out_final[s, 9] = w[s]
        out_final[s, 10] = p[s]
        out_final[s, 11] = q[s]
        out_final[s, 12] = r[s]
        for j in range(n_thrusters):
            out_final[s, 13 + j] = rotors[j, s]


@numba.njit(nogil=True, cache=True)
def _record_state(out, k, px, py, pz, qw, qx, qy, qz, u, v, w, p, q, r, rotors):
    for s in range(px.shape[0]):
        out[s, k, 0] = px[s]
        out[s, k, 1] = py[s]
        out[s, k, 2] = pz[s]
        out[s, k, 3] = qw[s]
        out[s, k, 4] = qx[s]
        out[s, k, 5] = qy[s]
        out[s, k, 6] = qz[s]
        out[s, k, 7] = u[s]
        out[s, k, 8] = v[s]
        out[s, k, 9] = w[s]
        out[s, k, 10] = p[s]
        out[s, k, 11] = q[s]
        out[s, k, 12] = r[s]
        for j in range(rotors.shape[0]):
            out[s, k, 13 + j] = rotors[j, s]


def _model_constants(setup: RolloutSetup) -> dict:
    vehicle = setup.vehicle
    faults = setup.faults
    n = vehicle.thruster_count
    mass = vehicle.mass_matrix
    mass = 0.5 * (mass + mass.T)
    if np.any(mass[:3, :3] != np.diag(np.diag(mass[:3, :3]))):
        raise ValueError('the kernel needs a diagonal translational mass block M11')
    r_g = np.array(vehicle.center_of_gravity)
    r_b = np.array(vehicle.center_of_buoyancy)
    offsets = np.full(n, -1, dtype=np.int64)
    for position, j in enumerate(setup.driven):
        offsets[j] = position * setup.basis.size
    return {
        'features': np.ascontiguousarray(setup.features()),
        'roles': np.array(setup.roles, dtype=np.int64),
        'param_offset': offsets,
        # Inverted thrusters fly the depth hold reversed, as in rollout.depth_hold_command.
        'depth_sign': np.array([
            math.copysign(1.0, t.direction[2]) * (-1.0 if inverted else 1.0)
            for t, inverted in zip(vehicle.thrusters, faults.inverted)]),
        'command_lo': np.array(vehicle.command_min),
        'command_hi': np.array(vehicle.command_max),
        'stuck': faults.stuck_mask(),
        'stuck_value': np.nan_to_num(faults.stuck_values()),
        'thrust_gain': faults.thrust_gain() * vehicle.max_thrust,
        'lag': dynamics.rotor_lag_gain(setup.dt, vehicle.thruster_time_constant),
        'allocation': np.ascontiguousarray(vehicle.thruster_allocation),
        'm': tuple(float(x) for x in mass.ravel()),
        'lin': tuple(float(x) for x in vehicle.linear_damping),
        'quad': tuple(float(x) for x in vehicle.quadratic_damping),
        # -g(eta) = [(W - B) k; (W r_g - B r_b) x k]: we pass W - B and W r_g - B r_b.
        'net_weight': vehicle.weight - vehicle.buoyancy,
        'moment_arm': tuple(float(x) for x in vehicle.weight * r_g - vehicle.buoyancy * r_b),
        'kp': float(vehicle.depth_hold.kp),
        'kd': float(vehicle.depth_hold.kd),
    }


def run(setup: RolloutSetup, thetas: np.ndarray, noise: np.ndarray | None,
        record: bool) -> RolloutResult:
    """Run the kernel for S parameter vectors; see rollout.batched_rollout."""
    thetas = np.asarray(thetas, dtype=float)
    if thetas.ndim == 1:
        thetas = thetas[None, :]
    candidates = thetas.shape[0]
    if thetas.shape != (candidates, setup.parameter_count):
        raise ValueError(f'thetas must be (S, {setup.parameter_count}), got {thetas.shape}')
    n = setup.vehicle.thruster_count
    if noise is None:
        noise_t = np.zeros((1, 1, 1))
    else:
        noise = np.asarray(noise, dtype=float)
        if noise.shape != (candidates, setup.steps, n):
            raise ValueError(f'noise must be ({candidates}, {setup.steps}, {n}), got '
                             f'{noise.shape}')
        noise_t = np.ascontiguousarray(noise.transpose(1, 2, 0))
    size = dynamics.state_size(n)
    if record:
        states = np.empty((candidates, setup.steps + 1, size))
        commands = np.empty((candidates, setup.steps, n))
    else:
        states = np.empty((1, 1, 1))
        commands = np.empty((1, 1, 1))
    cost = np.empty(candidates)
    time_to_target = np.empty(candidates)
    final = np.empty((candidates, size))
    constants = _model_constants(setup)
    _rollout(np.array(setup.start), np.ascontiguousarray(thetas.T), constants['features'],
             constants['roles'], constants['param_offset'], constants['depth_sign'],
             constants['command_lo'], constants['command_hi'], constants['stuck'],
             constants['stuck_value'], constants['thrust_gain'], constants['lag'],
             constants['allocation'], constants['m'], constants['lin'],
             constants['quad'], constants['net_weight'], constants['moment_arm'],
             constants['kp'], constants['kd'], setup.dt, np.array(setup.target),
             np.array(setup.target_velocity), setup.velocity_weight, setup.tolerance,
             noise_t, noise is not None, record, states, commands, cost, time_to_target, final)
    return RolloutResult(cost=cost, time_to_target=time_to_target, final_state=final,
                         states=states if record else None,
                         commands=commands if record else None)
