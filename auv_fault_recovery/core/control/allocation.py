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
The planar allocation of a vehicle with known faults: what its thrusters left can still do.

PlanarAllocation decides, by the rank of the (X, Y) rows, which planar demands the
controllable thrusters meet, and how (AllocationMode).

The variable of thruster j is its healthy-equivalent thrust phi_j = T_j |c_j| c_j (T_j its
max_thrust for c_j >= 0, its reverse_thrust below); its column in the planar rows (X, Y, N) of B is
scaled by its known thrust gain (efficiency, negative where inverted), so partial and inverted
thrusters are used with their gain. A stuck thruster's steady thrust (its stuck command through the
thrust law) is a known wrench w_s, subtracted from every demand. Why not least squares over (X, Y,
N): with surge_port dead the remaining surge and sway thrusters cannot give position and heading
together (rank 2), and a least-squares compromise across newtons and newton-metres traded the surge
demand against the yaw demand into almost no thrust; the old re-allocation parked 1.9 to 9.9 m off
the goal from rest (issues #10, #16). Instead, by the rank of the (X, Y) rows:
  - FULL (rank 2: body X and Y both reachable): position first. phi = K_xy tau_xy + k_N
    tau_N with K_xy = (I - k_N A_N) A_xy^+ and k_N = (A_N P)^+, P = I - A_xy^+ A_xy: the yaw
    demand acts only in the null space of the position rows. Where that null space cannot turn
    the vehicle (surge_port or surge_starboard dead or stuck) the heading floats: the position is
    still reachable from any heading, and the vehicle crabs toward the goal as it turns.
  - STEERED (rank 1: only one body direction d, e.g. sway dead): the vehicle turns d (or
    -d) onto the planar force the position loop asks for and pushes along d with its
    projection; rows [d^T A_xy; A_N], heading first (without it there is no way to the goal).
  - AllocationMode.NONE (rank 0): nothing moves the vehicle in the plane; depth hold only.
Saturation keeps the priority: the first demand is scaled by the largest s1 in [0, 1] that keeps
every thruster within its limits, then the second by the largest s2 that fits in what is left;
scaling, not clipping, keeps the direction of the planar force.
"""

from enum import IntEnum

from auv_fault_recovery.core.model import dynamics, FaultState, VehicleConfig
import numpy as np

PLANAR_AXES = (0, 1, 5)
"""Rows of the 6-DOF wrench the planar allocation acts on: X (surge), Y (sway), N (yaw)."""


class AllocationMode(IntEnum):
    """
    What the controllable horizontal thrusters can do in the plane, by the rank of (X, Y).

    An IntEnum: the compiled feedback kernel receives the mode as its integer value.
    """

    NONE = 0        # rank 0: nothing moves the vehicle in the plane; depth hold only
    FULL = 1        # rank 2: body X and Y both reachable; position first
    STEERED = 2     # rank 1: one body direction d; the vehicle turns d onto the force


def _pinv(matrix: np.ndarray, rcond: float) -> np.ndarray:
    if matrix.size == 0 or not np.any(matrix):
        return np.zeros(matrix.shape[::-1])
    return np.linalg.pinv(matrix, rcond=rcond)


def _rank(matrix: np.ndarray, rcond: float) -> int:
    if matrix.size == 0:
        return 0
    singular = np.linalg.svd(matrix, compute_uv=False)
    return int(np.sum(singular > rcond * max(singular.max(), 1e-300))) if singular.max() > 1e-9 \
        else 0


class PlanarAllocation:
    """
    The reduced allocation of a vehicle with known faults (see the module docstring).

    Attributes used by the laws and the kernel: columns (controllable horizontal thrusters),
    vertical (controllable vertical thrusters), mode, heading_controllable, position_map (m, 2)
    for FULL, direction (2,), along_map (m,) for STEERED, heading_map (m,), the
    stuck wrench (X, Y, N), force limits, the planar mass, damping and restoring terms.
    """

    def __init__(self, vehicle: VehicleConfig, faults: FaultState, rcond: float) -> None:
        n = vehicle.thruster_count
        if not isinstance(faults, FaultState) or faults.thruster_count != n:
            raise ValueError(f'faults: expected a FaultState of {n} thrusters, got {faults!r}')
        controllable = faults.controllable()
        gain = faults.thrust_gain()
        self.columns = tuple(j for j in vehicle.indices_in_group('horizontal')
                             if controllable[j])
        self.vertical = tuple(j for j in vehicle.indices_in_group('vertical') if controllable[j])
        columns = list(self.columns)
        planar = vehicle.thruster_allocation[list(PLANAR_AXES)]
        allocation = planar[:, columns] * gain[columns]
        self.allocation = allocation
        stuck = faults.stuck_mask()
        stuck_thrust = np.where(stuck, gain * dynamics.thrust_from_rotor_speed(
            np.nan_to_num(faults.stuck_values()), vehicle.max_thrust, vehicle.reverse_thrust),
            0.0)
        self.stuck_wrench = planar @ stuck_thrust
        m = len(columns)
        self.position_map = np.zeros((m, 2))
        self.along_map = np.zeros(m)
        self.heading_map = np.zeros(m)
        self.direction = np.zeros(2)
        self.heading_controllable = False
        rows_xy = allocation[:2]
        rank_xy = _rank(rows_xy, rcond)
        if rank_xy == 2:
            self.mode = AllocationMode.FULL
            position = _pinv(rows_xy, rcond)
            null = np.eye(m) - position @ rows_xy
            yaw_in_null = allocation[2] @ null
            if np.linalg.norm(yaw_in_null) > rcond * max(np.linalg.norm(allocation[2]), 1e-300):
                self.heading_controllable = True
                self.heading_map = yaw_in_null / float(yaw_in_null @ yaw_in_null)
                position = position - np.outer(self.heading_map, allocation[2] @ position)
            self.position_map = position
        elif rank_xy == 1:
            self.mode = AllocationMode.STEERED
            u, _, _ = np.linalg.svd(rows_xy)
            direction = u[:, 0]
            # Sign convention: the direction with a non-negative largest entry (+X for sway
            # dead), so that "forward" is forward.
            if direction[np.argmax(np.abs(direction))] < 0.0:
                direction = -direction
            self.direction = direction
            rows = np.vstack([direction @ rows_xy, allocation[2]])
            if _rank(rows, rcond) == 2:
                self.heading_controllable = True
                steered = _pinv(rows, rcond)
                self.along_map = steered[:, 0]
                self.heading_map = steered[:, 1]
            else:
                self.along_map = _pinv(rows[:1], rcond)[:, 0]
        else:
            self.mode = AllocationMode.NONE
        max_thrust = vehicle.max_thrust[columns]
        self.max_thrust = max_thrust
        self.reverse_thrust = vehicle.reverse_thrust[columns]
        self.command_min = vehicle.command_min[columns]
        self.command_max = vehicle.command_max[columns]
        # Thrust limits of each column at its command limits (phi = T |c| c).
        self.force_min = -self.reverse_thrust * self.command_min ** 2 * (self.command_min < 0.0)
        self.force_max = max_thrust * self.command_max ** 2 * (self.command_max > 0.0)
        mass = np.diag(vehicle.mass_matrix)
        self.mass = mass[list(PLANAR_AXES)]
        self.linear_damping = np.asarray(vehicle.linear_damping)[list(PLANAR_AXES)]
        self.quadratic_damping = np.asarray(vehicle.quadratic_damping)[list(PLANAR_AXES)]
        d = self.direction
        self.along_mass = float(d @ (self.mass[:2] * d))
        self.along_linear_damping = float(d @ (self.linear_damping[:2] * d))
        self.along_quadratic_damping = float(d @ (self.quadratic_damping[:2] * d))
        # g(eta) on the planar rows: -(W - B) k_xy and -((W r_g - B r_b) x k)_z, k = R^T e_z.
        self.net_weight = vehicle.weight - vehicle.buoyancy
        self.moment_arm = vehicle.weight * np.array(vehicle.center_of_gravity) - \
            vehicle.buoyancy * np.array(vehicle.center_of_buoyancy)

    @property
    def holds_position(self) -> bool:
        """
        Return True when the vehicle can stop and stay on a point.

        That needs a planar force of the controllable thrusters that cancels the stuck
        wrench's force. Stuck sway, with the sway direction lost, cannot: its 8.1 N at 0.3
        acts across d with nothing to oppose it, and the vehicle circles the goal 0.2 to 0.9 m
        off (bench_feedback).
        """
        if self.mode == AllocationMode.FULL:
            return True
        if self.mode == AllocationMode.STEERED:
            d = self.direction
            across = d[0] * self.stuck_wrench[1] - d[1] * self.stuck_wrench[0]
            return bool(abs(across) <= 1e-9 * max(1.0, float(np.abs(self.stuck_wrench).max())))
        return False

    @property
    def mode_name(self) -> str:
        """Return 'none', 'full' or 'steered'."""
        return self.mode.name.lower()

    def restoring(self, state: np.ndarray) -> np.ndarray:
        """Return g(eta) on the rows X, Y, N (what the velocity loop compensates)."""
        x, y, z, w = state[4], state[5], state[6], state[3]
        k0 = 2.0 * (x * z - y * w)
        k1 = 2.0 * (y * z + x * w)
        a = self.moment_arm
        return np.array([-self.net_weight * k0, -self.net_weight * k1,
                         -(a[0] * k1 - a[1] * k0)])

    def combine(self, base: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        """Return base + s1 first + s2 second with the largest s1, then s2, within the limits."""
        base = np.clip(base, self.force_min, self.force_max)
        scale = _fit(base, first, self.force_min, self.force_max)
        base = base + scale * first
        return base + _fit(base, second, self.force_min, self.force_max) * second

    def commands(self, thrust: np.ndarray) -> np.ndarray:
        """Return the commands of the columns that give healthy-equivalent thrusts phi."""
        command = dynamics.command_for_thrust(thrust, self.max_thrust, self.reverse_thrust)
        return np.clip(command, self.command_min, self.command_max)

    def thrust(self, command: np.ndarray) -> np.ndarray:
        """Return the healthy-equivalent thrusts phi of the columns' commands (clipped)."""
        command = np.clip(command, self.command_min, self.command_max)
        return dynamics.thrust_from_rotor_speed(command, self.max_thrust, self.reverse_thrust)


def _fit(base: np.ndarray, step: np.ndarray, low: np.ndarray, high: np.ndarray) -> float:
    """Return the largest s in [0, 1] with low <= base + s step <= high."""
    scale = 1.0
    for b, d, lo, hi in zip(base, step, low, high):
        if d > 0.0:
            scale = min(scale, (hi - b) / d)
        elif d < 0.0:
            scale = min(scale, (lo - b) / d)
    return max(scale, 0.0)
