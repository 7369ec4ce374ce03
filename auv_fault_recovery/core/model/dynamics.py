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
Rigid-body dynamics of an underwater vehicle in Fossen's notation, as pure functions.

M nu_dot + C(nu) nu + D(nu) nu + g(eta) = tau,   eta_dot = J(eta) nu,   tau = B f.

Frames: world NED, body FRD, origin at the centre of buoyancy. The attitude is carried as a unit
quaternion q = (q_w, q_x, q_y, q_z) body -> NED (Fossen 2011, Sec. 2.2.2): no gimbal lock and no
trigonometry in the hot loop. Euler angles (phi, theta, psi) are for the interface only.

The full state vector of one vehicle is laid out as STATE_* below: position (3), quaternion (4),
body velocity nu (6) and the normalised rotor speed of each thruster.
"""

import numpy as np

STATE_POSITION = slice(0, 3)
STATE_QUATERNION = slice(3, 7)
STATE_LINEAR_VELOCITY = slice(7, 10)
STATE_ANGULAR_VELOCITY = slice(10, 13)
STATE_VELOCITY = slice(7, 13)
STATE_ROTOR_OFFSET = 13


def state_size(thruster_count: int) -> int:
    """Return the length of the state vector for a vehicle with this many thrusters."""
    return STATE_ROTOR_OFFSET + thruster_count


def skew(a: np.ndarray) -> np.ndarray:
    """Return S(a), the matrix with S(a) b = a x b."""
    return np.array([[0.0, -a[2], a[1]],
                     [a[2], 0.0, -a[0]],
                     [-a[1], a[0], 0.0]])


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return a x b for 3-vectors (np.cross costs ten times more on such small vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def rigid_body_mass_matrix(mass: float, inertia_cog: np.ndarray, r_g: np.ndarray) -> np.ndarray:
    """Return M_RB about the body origin, CoG at r_g (Fossen 2011, eq. 3.44)."""
    s_rg = skew(r_g)
    inertia_origin = inertia_cog - mass * s_rg @ s_rg   # parallel-axis theorem
    return np.block([[mass * np.eye(3), -mass * s_rg],
                     [mass * s_rg, inertia_origin]])


def coriolis_matrix(mass_matrix: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """
    Return C(nu) for a mass matrix M, skew-symmetric by construction (Fossen 2011, eq. 6.43).

    C(nu) = [[0, -S(M11 nu1 + M12 nu2)], [-S(M11 nu1 + M12 nu2), -S(M21 nu1 + M22 nu2)]].
    Linear in M, so C = C_RB + C_A follows from M = M_RB + M_A.
    """
    m = 0.5 * (mass_matrix + mass_matrix.T)
    a = m[:3, :3] @ nu[:3] + m[:3, 3:] @ nu[3:]
    b = m[3:, :3] @ nu[:3] + m[3:, 3:] @ nu[3:]
    c = np.zeros((6, 6))
    c[:3, 3:] = -skew(a)
    c[3:, :3] = -skew(a)
    c[3:, 3:] = -skew(b)
    return c


def damping_matrix(linear: np.ndarray, quadratic: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """Return D(nu) = diag(linear) + diag(quadratic * |nu|)."""
    return np.diag(np.asarray(linear) + np.asarray(quadratic) * np.abs(nu))


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """Return R(q), the rotation body -> NED, for a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def quaternion_rates(q: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Return q_dot = 1/2 T(q) omega for body angular velocity omega (Fossen 2011, eq. 2.84)."""
    w, x, y, z = q
    p, qq, r = omega
    return 0.5 * np.array([-x * p - y * qq - z * r,
                           w * p - z * qq + y * r,
                           z * p + w * qq - x * r,
                           -y * p + x * qq + w * r])


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Return the unit quaternion of the zyx Euler angles (phi, theta, psi)."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.array([cr * cp * cy + sr * sp * sy,
                     sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy])


def quaternion_to_euler(q: np.ndarray) -> np.ndarray:
    """Return the zyx Euler angles (phi, theta, psi) of unit quaternions, shape (..., 4)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def restoring_forces(rotation: np.ndarray, weight: float, buoyancy: float, r_g: np.ndarray,
                     r_b: np.ndarray) -> np.ndarray:
    """Return g(eta): weight at r_g, buoyancy at r_b, on the left-hand side (Fossen eq. 4.6)."""
    down_in_body = rotation.T @ np.array([0.0, 0.0, 1.0])
    f_g = weight * down_in_body
    f_b = -buoyancy * down_in_body
    return -np.concatenate([f_g + f_b, cross3(r_g, f_g) + cross3(r_b, f_b)])


def kinetic_energy(mass_matrix: np.ndarray, nu: np.ndarray) -> float:
    """Return T = 1/2 nu^T M nu."""
    return 0.5 * float(nu @ mass_matrix @ nu)


def current_acceleration(nu: np.ndarray, current_body: np.ndarray) -> np.ndarray:
    """
    Return nu_c_dot = [-omega x nu_c; 0], how a current constant in NED changes in the body.

    nu_c = R^T v_c with v_c fixed: d/dt (R^T v_c) = (R S(omega))^T v_c = -omega x R^T v_c
    (R_dot = R S(omega), Fossen 2011, eq. 2.49).
    """
    return np.concatenate([-cross3(np.asarray(nu)[3:], np.asarray(current_body)), np.zeros(3)])


def body_acceleration(vehicle, nu: np.ndarray, tau: np.ndarray, restoring: np.ndarray,
                      current_body: np.ndarray | None = None) -> np.ndarray:
    """
    Return nu_dot = M^-1 (tau - C_RB(nu) nu - C_A(nu_r) nu_r - D(nu_r) nu_r - g + M_A nu_c_dot).

    nu is the body velocity over ground, nu_r = nu - nu_c the velocity relative to a current
    nu_c = [R^T v_c; 0] (v_c constant and irrotational in NED, given here in the body frame).
    The rigid body sees nu, the hydrodynamic terms see nu_r (Fossen 2011, eqs. 10.1-10.2):
    M_RB nu_dot + C_RB(nu) nu + M_A nu_r_dot + C_A(nu_r) nu_r + D(nu_r) nu_r + g = tau, and
    M_A nu_r_dot = M_A nu_dot - M_A nu_c_dot with nu_c_dot = -omega x nu_c (the current turns in
    the body while the vehicle turns; current_acceleration), which gives the line above. It is
    kept, as Fossen's PythonVehicleSimulator (remus100.py) keeps it: leaving it out moved the
    vehicle 0.069 m in 60 s at 0.05 m/s while turning, 0.41 m at 0.3 m/s (issue #11).
    Without a current C_RB + C_A = C(nu) of M = M_RB + M_A.
    """
    linear = np.asarray(vehicle.linear_damping)
    quadratic = np.asarray(vehicle.quadratic_damping)
    if current_body is None:
        hydro = coriolis_matrix(vehicle.mass_matrix, nu) @ nu + \
            damping_matrix(linear, quadratic, nu) @ nu
    else:
        nu_r = nu - np.concatenate([current_body, np.zeros(3)])
        hydro = coriolis_matrix(vehicle.rigid_body_mass_matrix, nu) @ nu + \
            coriolis_matrix(vehicle.added_mass_matrix, nu_r) @ nu_r + \
            damping_matrix(linear, quadratic, nu_r) @ nu_r - \
            vehicle.added_mass_matrix @ current_acceleration(nu, current_body)
    return vehicle.inverse_mass_matrix @ (tau - hydro - restoring)


def velocity_step(vehicle, nu: np.ndarray, tau: np.ndarray, restoring: np.ndarray, dt: float,
                  current_body: np.ndarray | None = None) -> np.ndarray:
    """
    Return nu_{k+1} of one step with the damping taken implicitly.

    (M + dt D(nu_r,k)) nu_{k+1} = M nu_k + dt (tau - C_RB(nu_k) nu_k - C_A(nu_r,k) nu_r,k - g
                                              + D(nu_r,k) nu_c + M_A nu_c_dot(nu_k)),
    the terms of body_acceleration (current_body: R(q_k)^T v_c; None: no current).

    The rotational inertia of Girona 500 (8 kg m^2, no rotational added mass) against its
    angular damping (130 N m s/rad plus 180 |p|) has a time constant below 0.07 s: explicit
    Euler at dt = 0.1 s diverges. Taking the (diagonal) damping at the new velocity, with its
    coefficient from the old one, is unconditionally stable for it and costs one 6 x 6 solve.
    Coriolis, restoring and current terms stay explicit: they are slow at these speeds.
    """
    linear = np.asarray(vehicle.linear_damping)
    quadratic = np.asarray(vehicle.quadratic_damping)
    mass = vehicle.mass_matrix
    if current_body is None:
        nu_current = np.zeros(6)
        explicit = coriolis_matrix(mass, nu) @ nu
    else:
        nu_current = np.concatenate([current_body, np.zeros(3)])
        nu_r = nu - nu_current
        explicit = coriolis_matrix(vehicle.rigid_body_mass_matrix, nu) @ nu + \
            coriolis_matrix(vehicle.added_mass_matrix, nu_r) @ nu_r - \
            vehicle.added_mass_matrix @ current_acceleration(nu, current_body)
    damping = damping_matrix(linear, quadratic, nu - nu_current)
    rhs = mass @ nu + dt * (tau - explicit - restoring + damping @ nu_current)
    return np.linalg.solve(mass + dt * damping, rhs)


def thrust_from_rotor_speed(rotor_speed: np.ndarray, max_thrust: np.ndarray,
                            reverse_thrust: np.ndarray | None = None) -> np.ndarray:
    """
    Return thrust = T |s| s: the quadratic propeller law c_t |n| n, normalised.

    T is max_thrust for s >= 0 and reverse_thrust (default: max_thrust) for s < 0: a propeller
    pushes less in reverse. Evaluated as T |s| s in that order, so that equal limits give the
    same bits as the symmetric law.
    """
    if reverse_thrust is None:
        return max_thrust * np.abs(rotor_speed) * rotor_speed
    return np.where(rotor_speed >= 0.0, max_thrust, reverse_thrust) * np.abs(rotor_speed) * \
        rotor_speed


def command_for_thrust(thrust: np.ndarray, max_thrust: np.ndarray,
                       reverse_thrust: np.ndarray | None = None) -> np.ndarray:
    """Return the rotor speed s whose steady thrust is `thrust`: the inverse of the law above."""
    thrust = np.asarray(thrust, dtype=float)
    scale = max_thrust if reverse_thrust is None else np.where(thrust >= 0.0, max_thrust,
                                                               reverse_thrust)
    return np.sign(thrust) * np.sqrt(np.abs(thrust) / scale)


def rotor_lag_gain(dt: float, time_constant: float) -> float:
    """Return 1 - exp(-dt / tau): the exact zero-order-hold step of a first-order lag."""
    return float(-np.expm1(-dt / time_constant))
