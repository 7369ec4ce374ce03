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
The per-step passes of the compiled rollout kernels, over S candidates at once.

Every kernel (the open-loop _open_loop_kernel._rollout, the feedback kernel) advances S candidates
by one step as a sequence of these passes. The layout is structure-of-arrays: each state component
is its own float64 row of S candidates (px, py, pz, qw, qx, qy, qz, u, v, w, p, q, r; rotors is
(n, S); tau is (6, S)), and each pass is one loop over the candidates with no inner loop of its
own, which LLVM vectorises (AVX2: 4 lanes). The physics is exactly that of
rollout.simulate_step; tests hold the kernels to the scalar reference to 1e-9.

Per-run model perturbations (uncertainty.ModelPerturbation) enter as rows of S: thrust_scale in
thruster_pass, added_mass_scale, damping_scale and the NED current in rigid_body_pass. A kernel
without them passes rows of ones and zeros (the cost is a few multiplications per candidate).

Caching: numba's cache of a function does not notice a change in a jitted function it calls
from another file (numba issues #1833, #9483; the documented limitation of `cache=True`): a
kernel cached before an edit of this file would keep the old passes. A kernel that calls these
passes and is cached must therefore be built as a closure over PASSES_DIGEST (the hash of this
file), which numba puts into the cache key of a closure (caching._CacheImpl._index_key hashes
the closure's cell contents); see _open_loop_kernel._build_rollout:

    def _build(passes_digest):
        @numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH)
        def kernel(...):
            if passes_digest == 0:      # never true: puts the digest into the closure
                return
            ...
        return kernel
    kernel = _build(PASSES_DIGEST)
"""

import hashlib
import math
from pathlib import Path

import llvmlite.binding
import numba

# LLVM's loop vectoriser gives up on a loop that needs more run-time alias checks than
# -vectorize-memory-check-threshold (128). The rigid-body pass reads and writes the 13 state
# rows, separate arrays that numba cannot mark noalias, so it needs about 150 pairwise checks:
# it stayed scalar, at less than half the speed vectorised (AVX2, 4 lanes; doc/results.md, 16
# December). The checks run once per pass, not per candidate. The option is process-wide, only
# lets LLVM vectorise more loops, and acts when a function compiles (a kernel loaded from the
# numba cache keeps the code it was built with; editing a kernel's file invalidates that cache).
llvmlite.binding.set_option('', '-vectorize-memory-check-threshold=512')

# Fast-math without 'nnan' and 'ninf': an infinite time to target is meaningful here. Every
# kernel and pass compiles with this set and error_model='numpy' (no ZeroDivisionError checks).
FASTMATH = {'contract', 'arcp', 'nsz', 'reassoc', 'afn'}

# The per-step passes are inlined into each kernel by numba itself (its IR, before LLVM). Left
# to LLVM's inliner, the feedback kernel (a larger caller) kept rigid_body_pass as a call, whose
# array arguments may alias as far as LLVM knows; inlined, the rows are the kernel's own
# allocations and it ran nearly twice as fast. Compiling takes longer (the passes are compiled
# into every kernel, about twice as long on a fresh cache). Figures: doc/results.md, 16 December.
PASS_INLINE = 'always'

# The hash of this file, for the cache key of the kernels that call the passes (see above).
PASSES_DIGEST = int.from_bytes(hashlib.sha256(Path(__file__).read_bytes()).digest()[:7],
                               'little') | 1


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH, inline=PASS_INLINE)
def noise_pass(noise, k, commands):
    """
    Add step k's command noise to S candidates: commands[j, s] += noise[s, k, j].

    noise (S, K, n): in the callers' layout (run s's step k is one cache line of n values),
    read in place, run by run. A transposed (K, n, S) copy, 3.6 MB for S = 150 and K = 600,
    cost more than this pass does over the K steps (doc/results.md, 18 December).
    commands (n, S) in/out: the asked commands, before thruster_pass.
    """
    n_thrusters = commands.shape[0]
    for s in range(commands.shape[1]):
        for j in range(n_thrusters):
            commands[j, s] += noise[s, k, j]


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH, inline=PASS_INLINE)
def thruster_pass(commands, j, lo, hi, stuck, stuck_value, gain, reverse_gain, thrust_scale, lag,
                  allocation_t, rotors, thrust, tau):
    """
    Apply one thruster's command to S candidates: saturation, stuck rotor, lag, thrust, wrench.

    Steps 2 to 5 of rollout's module docstring, for thruster j (the rows j of the (n, S) and
    (n, 6) arrays are indexed in place, not taken as views: a view is reference-counted, two
    atomic operations, and without views the open-loop kernel's fixed cost per call fell to a
    third; doc/results.md, 17 December):
    commands (n, S), row j in: the asked command (policy or feedback, plus noise); out: the
        applied command (clipped at [lo, hi], or the stuck value), to record.
    lo, hi (float): the thruster's command limits (vehicle.command_min[j], command_max[j]).
    stuck (bool), stuck_value (float): the rotor follows stuck_value whatever is asked
        (faults.stuck_mask()[j], nan_to_num(faults.stuck_values())[j]).
    gain (float): thrust at a rotor speed of 1, fault included:
        faults.thrust_gain()[j] * vehicle.max_thrust[j] (N; negative when inverted).
    reverse_gain (float): the same at a rotor speed of -1, with vehicle.reverse_thrust[j]
        (a propeller pushes less in reverse; equal to gain for a symmetric thruster, which
        then gives the same bits as one gain).
    thrust_scale (S,): per-run factor on the thrust (ModelPerturbation.thrust_scale; ones).
    lag (float): dynamics.rotor_lag_gain(dt, vehicle.thruster_time_constant).
    allocation_t (n, 6): B^T; row j is B[:, j], the wrench per newton of thrust.
    rotors (n, S), row j in/out: the normalised rotor speed s_j, advanced by one step.
    thrust (S,) out: the thrust f_j (N), scratch the caller may read.
    tau (6, S) in/out: f_j B[:, j] is added (the caller zeroes it before the first thruster).
    """
    n_candidates = commands.shape[1]
    if stuck:
        lo = stuck_value
        hi = stuck_value
    for s in range(n_candidates):
        c = min(max(commands[j, s], lo), hi)
        commands[j, s] = c
        speed = rotors[j, s] + lag * (c - rotors[j, s])
        rotors[j, s] = speed
        g = gain if speed >= 0.0 else reverse_gain
        thrust[s] = g * thrust_scale[s] * abs(speed) * speed
    for axis in range(6):
        b = allocation_t[j, axis]
        if b != 0.0:
            for s in range(n_candidates):
                tau[axis, s] += b * thrust[s]


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH, inline=PASS_INLINE)
def rigid_body_pass(dt, m_rb, added_mass, lin, quad, net_weight, moment_arm, added_mass_scale,
                    damping_scale, current_n, current_e, current_d, tau,
                    px, py, pz, qw, qx, qy, qz, u, v, w, p, q, r):
    """
    Advance the rigid body of S candidates by one semi-implicit Euler step under tau.

    Step 6 of rollout's module docstring, with dynamics.velocity_step's current terms:
      (M + dt D(nu_r)) nu' = M nu + dt (tau - C_RB(nu) nu - C_A(nu_r) nu_r - g(eta)
                                        + D(nu_r) nu_c + M_A nu_c_dot),
      nu_r = nu - nu_c, nu_c = [R(q)^T v_c; 0], nu_c_dot = [-omega x R(q)^T v_c; 0],
    then p' = p + dt R(q) nu1' (velocity over ground) and q' = q + dt 1/2 T(q) omega',
    renormalised; nu is the body velocity over ground, as in rollout.simulate_step.
    M = M_RB + a M_A and D = d (diag(lin) + diag(quad) |nu_r|) with the per-run factors a, d.

    dt (float): step, s.
    m_rb (36-tuple): the rigid-body mass matrix M_RB, row-major, symmetric; its translational
        block M_RB11 = m I must be diagonal (the solve below relies on it).
    added_mass (6-tuple): the diagonal of M_A (vehicle.added_mass).
    lin, quad (6-tuples): the diagonals of the linear and quadratic damping.
    net_weight (float): W - B, N.
    moment_arm (3-tuple): W r_g - B r_b, N m.
    added_mass_scale, damping_scale (S,): per-run factors a and d (ones when unperturbed).
    current_n, current_e, current_d (S,): the constant water current in NED, m/s (zeros).
    tau (6, S): the thrusters' wrench (thruster_pass).
    px .. r (S,) in/out: the state rows, advanced by one step.
    """
    n_candidates = px.shape[0]
    ma0, ma1, ma2 = added_mass[0], added_mass[1], added_mass[2]
    ma3, ma4, ma5 = added_mass[3], added_mass[4], added_mass[5]
    wx, wy, wz = moment_arm[0], moment_arm[1], moment_arm[2]
    # E = M12, the coupling block of the (symmetric) mass matrix; M_A is diagonal, so E is
    # M_RB's, the same for every candidate.
    e00, e01, e02 = m_rb[3], m_rb[4], m_rb[5]
    e10, e11, e12 = m_rb[9], m_rb[10], m_rb[11]
    e20, e21, e22 = m_rb[15], m_rb[16], m_rb[17]
    h = 0.5 * dt
    for s in range(n_candidates):
        uu = u[s]
        vv = v[s]
        ww = w[s]
        pp = p[s]
        qq = q[s]
        rr = r[s]
        w0 = qw[s]
        x0 = qx[s]
        y0 = qy[s]
        z0 = qz[s]
        # R(q), body -> NED; its last row k = R^T e_z is the down direction in the body frame.
        r00 = 1.0 - 2.0 * (y0 * y0 + z0 * z0)
        r01 = 2.0 * (x0 * y0 - z0 * w0)
        r02 = 2.0 * (x0 * z0 + y0 * w0)
        r10 = 2.0 * (x0 * y0 + z0 * w0)
        r11 = 1.0 - 2.0 * (x0 * x0 + z0 * z0)
        r12 = 2.0 * (y0 * z0 - x0 * w0)
        k0 = 2.0 * (x0 * z0 - y0 * w0)
        k1 = 2.0 * (y0 * z0 + x0 * w0)
        k2 = 1.0 - 2.0 * (x0 * x0 + y0 * y0)
        # The current in the body frame, R^T v_c, and the velocity relative to the water.
        cn = current_n[s]
        ce = current_e[s]
        cd = current_d[s]
        cb0 = r00 * cn + r10 * ce + k0 * cd
        cb1 = r01 * cn + r11 * ce + k1 * cd
        cb2 = r02 * cn + r12 * ce + k2 * cd
        ur = uu - cb0
        vr = vv - cb1
        wr = ww - cb2
        # M_RB nu: a = M11 nu1 + M12 nu2, b = M21 nu1 + M22 nu2.
        a0 = (m_rb[0] * uu + m_rb[1] * vv + m_rb[2] * ww + m_rb[3] * pp + m_rb[4] * qq
              + m_rb[5] * rr)
        a1 = (m_rb[6] * uu + m_rb[7] * vv + m_rb[8] * ww + m_rb[9] * pp + m_rb[10] * qq
              + m_rb[11] * rr)
        a2 = (m_rb[12] * uu + m_rb[13] * vv + m_rb[14] * ww + m_rb[15] * pp + m_rb[16] * qq
              + m_rb[17] * rr)
        b0 = (m_rb[18] * uu + m_rb[19] * vv + m_rb[20] * ww + m_rb[21] * pp + m_rb[22] * qq
              + m_rb[23] * rr)
        b1 = (m_rb[24] * uu + m_rb[25] * vv + m_rb[26] * ww + m_rb[27] * pp + m_rb[28] * qq
              + m_rb[29] * rr)
        b2 = (m_rb[30] * uu + m_rb[31] * vv + m_rb[32] * ww + m_rb[33] * pp + m_rb[34] * qq
              + m_rb[35] * rr)
        # This run's M_A (diagonal), and M_A nu_r in its two halves.
        scale = added_mass_scale[s]
        am0 = scale * ma0
        am1 = scale * ma1
        am2 = scale * ma2
        am3 = scale * ma3
        am4 = scale * ma4
        am5 = scale * ma5
        aa0 = am0 * ur
        aa1 = am1 * vr
        aa2 = am2 * wr
        ba0 = am3 * pp
        ba1 = am4 * qq
        ba2 = am5 * rr
        # C_RB(nu) nu + C_A(nu_r) nu_r = [nu2 x (a + a_A); nu1 x a + nu1_r x a_A
        # + nu2 x (b + b_A)] (dynamics.coriolis_matrix; no work on nu and nu_r respectively).
        at0 = a0 + aa0
        at1 = a1 + aa1
        at2 = a2 + aa2
        bt0 = b0 + ba0
        bt1 = b1 + ba1
        bt2 = b2 + ba2
        c0 = qq * at2 - rr * at1
        c1 = rr * at0 - pp * at2
        c2 = pp * at1 - qq * at0
        c3 = (vv * a2 - ww * a1) + (vr * aa2 - wr * aa1) + qq * bt2 - rr * bt1
        c4 = (ww * a0 - uu * a2) + (wr * aa0 - ur * aa2) + rr * bt0 - pp * bt2
        c5 = (uu * a1 - vv * a0) + (ur * aa1 - vr * aa0) + pp * bt1 - qq * bt0
        # M_A nu_c_dot, nu_c_dot = -omega x nu_c: the current, fixed in NED, turns in the body.
        f0 = -am0 * (qq * cb2 - rr * cb1)
        f1 = -am1 * (rr * cb0 - pp * cb2)
        f2 = -am2 * (pp * cb1 - qq * cb0)
        # Damping coefficients at nu_r,k, taken implicitly (dynamics.velocity_step).
        damping = damping_scale[s]
        d0 = damping * (lin[0] + quad[0] * abs(ur))
        d1 = damping * (lin[1] + quad[1] * abs(vr))
        d2 = damping * (lin[2] + quad[2] * abs(wr))
        d3 = damping * (lin[3] + quad[3] * abs(pp))
        d4 = damping * (lin[4] + quad[4] * abs(qq))
        d5 = damping * (lin[5] + quad[5] * abs(rr))
        l0 = m_rb[0] + am0 + dt * d0
        l1 = m_rb[7] + am1 + dt * d1
        l2 = m_rb[14] + am2 + dt * d2
        g00 = m_rb[21] + am3 + dt * d3
        g11 = m_rb[28] + am4 + dt * d4
        g22 = m_rb[35] + am5 + dt * d5
        # Right-hand side M nu_k + dt (tau - C - g + D nu_c + M_A nu_c_dot), M nu = a + M_A nu1.
        rhs0 = a0 + am0 * uu + dt * (tau[0, s] - c0 + net_weight * k0 + d0 * cb0 + f0)
        rhs1 = a1 + am1 * vv + dt * (tau[1, s] - c1 + net_weight * k1 + d1 * cb1 + f1)
        rhs2 = a2 + am2 * ww + dt * (tau[2, s] - c2 + net_weight * k2 + d2 * cb2 + f2)
        rhs3 = bt0 + dt * (tau[3, s] - c3 + wy * k2 - wz * k1)
        rhs4 = bt1 + dt * (tau[4, s] - c4 + wz * k0 - wx * k2)
        rhs5 = bt2 + dt * (tau[5, s] - c5 + wx * k1 - wy * k0)
        # Solve [[L, E], [E^T, G]] nu = y with L diagonal (M11 is: diagonal added mass)
        # through the Schur complement S = G - E^T L^-1 E, a symmetric 3 x 3.
        i0 = 1.0 / l0
        i1 = 1.0 / l1
        i2 = 1.0 / l2
        s00 = g00 - (e00 * e00 * i0 + e10 * e10 * i1 + e20 * e20 * i2)
        s11 = g11 - (e01 * e01 * i0 + e11 * e11 * i1 + e21 * e21 * i2)
        s22 = g22 - (e02 * e02 * i0 + e12 * e12 * i1 + e22 * e22 * i2)
        s01 = m_rb[22] - (e00 * e01 * i0 + e10 * e11 * i1 + e20 * e21 * i2)
        s02 = m_rb[23] - (e00 * e02 * i0 + e10 * e12 * i1 + e20 * e22 * i2)
        s12 = m_rb[29] - (e01 * e02 * i0 + e11 * e12 * i1 + e21 * e22 * i2)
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
        # Position: p += dt R(q_k) nu1, the velocity over ground.
        px[s] += dt * (r00 * uu + r01 * vv + r02 * ww)
        py[s] += dt * (r10 * uu + r11 * vv + r12 * ww)
        pz[s] += dt * (k0 * uu + k1 * vv + k2 * ww)
        # Attitude: q += dt 1/2 T(q) omega, renormalised.
        w1 = w0 + h * (-x0 * pp - y0 * qq - z0 * rr)
        x1 = x0 + h * (w0 * pp - z0 * qq + y0 * rr)
        y1 = y0 + h * (z0 * pp + w0 * qq - x0 * rr)
        z1 = z0 + h * (-y0 * pp + x0 * qq + w0 * rr)
        norm = 1.0 / math.sqrt(w1 * w1 + x1 * x1 + y1 * y1 + z1 * z1)
        qw[s] = w1 * norm
        qx[s] = x1 * norm
        qy[s] = y1 * norm
        qz[s] = z1 * norm


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH, inline=PASS_INLINE)
def vertical_hold_pass(j, gain, kp, kd, attitude_gain, attitude, z_ref, pz, w, qw, qx, qy, qz, p,
                       q, commands):
    """
    Set vertical thruster j's command of every candidate: vertical_hold.py's law.

    gain: G's row j (depth, roll, pitch); without an attitude hold the depth term alone, as
    every release before issue #29 computed it; with one, roll and pitch from the quaternion as
    dynamics.quaternion_to_euler has them, and attitude_gain = (kp_roll, kd_roll, kp_pitch,
    kd_pitch).
    """
    g_z = gain[j, 0]
    if not attitude:
        for s in range(pz.shape[0]):
            commands[j, s] = g_z * (-kp * (pz[s] - z_ref) - kd * w[s])
        return
    g_roll = gain[j, 1]
    g_pitch = gain[j, 2]
    kp_roll = attitude_gain[0]
    kd_roll = attitude_gain[1]
    kp_pitch = attitude_gain[2]
    kd_pitch = attitude_gain[3]
    for s in range(pz.shape[0]):
        roll = math.atan2(2.0 * (qw[s] * qx[s] + qy[s] * qz[s]),
                          1.0 - 2.0 * (qx[s] * qx[s] + qy[s] * qy[s]))
        sine = min(max(2.0 * (qw[s] * qy[s] - qz[s] * qx[s]), -1.0), 1.0)
        pitch = math.asin(sine)
        commands[j, s] = (g_z * (-kp * (pz[s] - z_ref) - kd * w[s]) +
                          g_roll * (-kp_roll * roll - kd_roll * p[s]) +
                          g_pitch * (-kp_pitch * pitch - kd_pitch * q[s]))


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH, inline=PASS_INLINE)
def cost_pass(px, py, tx, ty, dt, tolerance, t_k, cost, time_hit):
    """
    Add step k's term of eq. (2) and note the first time within tolerance of the target.

    px, py (S,): the horizontal position at t_k (before the step); tx, ty (float): p_d;
    dt, tolerance, t_k (float); cost (S,) in/out: += ||p_k - p_d|| dt; time_hit (S,) in/out:
    t_k where the distance is <= tolerance and no earlier hit was noted (inf before).
    Called once more after the last step with dt = 0 and t_k = T: the final state can hit.
    """
    for s in range(px.shape[0]):
        dx = px[s] - tx
        dy = py[s] - ty
        d = math.sqrt(dx * dx + dy * dy)
        cost[s] += d * dt
        time_hit[s] = t_k if (d <= tolerance and time_hit[s] > t_k) else time_hit[s]


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH, inline=PASS_INLINE)
def ned_velocity(w0, x0, y0, z0, u, v, w):
    """Return the NED (north, east) velocity of a body velocity (u, v, w) at attitude q."""
    north = ((1.0 - 2.0 * (y0 * y0 + z0 * z0)) * u + 2.0 * (x0 * y0 - z0 * w0) * v
             + 2.0 * (x0 * z0 + y0 * w0) * w)
    east = (2.0 * (x0 * y0 + z0 * w0) * u + (1.0 - 2.0 * (x0 * x0 + z0 * z0)) * v
            + 2.0 * (y0 * z0 - x0 * w0) * w)
    return north, east


@numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH)
def final_velocity_cost(qw, qx, qy, qz, u, v, w, target_velocity, velocity_weight, cost,
                        out_cost):
    """
    Write eq. (2)'s total: out_cost = cost + w ||v_K - v_d||, v_K the NED (x, y) velocity.

    qw .. w (S,): the final state rows; target_velocity (2,): v_d; velocity_weight (float): w;
    cost (S,): the running sum of cost_pass; out_cost (S,) out.
    """
    for s in range(qw.shape[0]):
        north, east = ned_velocity(qw[s], qx[s], qy[s], qz[s], u[s], v[s], w[s])
        ex = north - target_velocity[0]
        ey = east - target_velocity[1]
        out_cost[s] = cost[s] + velocity_weight * math.sqrt(ex * ex + ey * ey)


@numba.njit(nogil=True, cache=True)
def record_state(out, k, px, py, pz, qw, qx, qy, qz, u, v, w, p, q, r, rotors):
    """
    Write the state rows into out[:, k, :], the (S, K + 1, 13 + n) layout of RolloutResult.

    Also writes the final state: record_state(final[:, None, :], 0, ...) with final (S, 13 + n).
    """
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
