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
The vehicle's normal go-to-point controller, and the fault-aware re-allocation baseline.

Control law (body frame FRD, the four controllable axes X, Y, Z, N; roll and pitch are left to
the metacentric restoring moment, CoG 5 cm below CoB, except for a vehicle with an attitude
hold, whose K and M rows are controlled too, toward zero roll and pitch, by the vertical hold's
own PD law: K = A_K d_roll, M = A_M d_pitch with the demands of vertical_hold.vertical_demands
and A the vertical group's roll and pitch authority (N m at full command), so the vehicle is
levelled as stiffly by this controller as by the hold everywhere else. A rate loop with the yaw
loop's gains, which it had first, asked for 1 N m where the Munk moment of a 0.5 m/s cruise
needs 10: the BlueROV2 Heavy pitched 56 deg on its way to a goal 5 m ahead):
  1. guidance: beyond `line_of_sight_radius` (horizontal distance to the goal) the vehicle heads
     for the goal (line of sight) and asks for surge only, cut by cos(heading error) so it turns
     before it speeds up; within the radius it holds the heading it had when it got there and
     asks for the body-frame velocity k_p e_b (surge and sway), so it slows down in proportion
     to the distance and stops on the goal without circling it. Depth: w_d = k_p e_z always.
     Speeds are capped (horizontal norm, vertical, yaw rate).
  2. velocity loop: a desired wrench tau = M_ii k_v (nu_d - nu) + D(nu_d) nu_d + g(eta): a
     proportional velocity loop on each axis, feed-forward of the damping at the desired speed
     and compensation of the restoring force (zero for a neutrally buoyant vehicle).
     Closed loop per translational axis: e'' + k_v e' + k_v k_p e = 0 (zeta = 0.91 with the
     default gains), so it stops without overshoot beyond a few mm.
  3. allocation: thruster forces f = B_u^+ tau over the usable thrusters (columns of failed
     ones removed, each column scaled by the thruster's known thrust gain), with a rank-aware
     pseudo-inverse (singular values below rcond times the largest are dropped) so that a nearly
     singular B never produces huge gains (PX4 #28589, shared/REFERENCE.md); axes no usable
     thruster acts on are dropped from tau.
  4. each force is clipped to what its thruster can give at its command limits (clipping, not
     scaling the whole vector, keeps the depth hold at full authority when the surge thrusters
     saturate) and turned into a command by inverting f = max_thrust |c| c:
     c = sign(f) sqrt(|f| / max_thrust).
"""

from dataclasses import dataclass
import math

from auv_fault_recovery.core.model import dynamics, FaultState, VehicleConfig
from auv_fault_recovery.core.model.validation import positive
from auv_fault_recovery.core.sim.vertical_hold import vertical_demands, vertical_wrench
import numpy as np

CONTROLLED_AXES = (0, 1, 2, 5)
"""Rows of the 6-DOF wrench the controller acts on: X (surge), Y (sway), Z (heave), N (yaw)."""
AXIS_NAMES = ('surge', 'sway', 'heave', 'yaw')
# And K (roll), M (pitch) for a vehicle with an attitude hold (VehicleConfig.attitude_hold):
# its metacentric height does not level it, so the controller asks for zero roll and pitch too,
# with the vertical hold's PD moments (the module docstring; issue #29).
ATTITUDE_AXES = (3, 4)
ATTITUDE_NAMES = ('roll', 'pitch')


@dataclass(frozen=True)
class NominalGains:
    """Gains and limits of the nominal controller (defaults tuned on the Girona 500 model)."""

    position_gain: float = 0.3          # 1/s, k_p: position error -> velocity setpoint
    velocity_gain: float = 1.0          # 1/s, k_v: velocity error -> acceleration
    max_speed: float = 0.5              # m/s, horizontal cruise (top speed 0.7 m/s)
    max_vertical_speed: float = 0.3     # m/s
    heading_gain: float = 0.8           # 1/s, heading error -> yaw-rate setpoint
    yaw_rate_gain: float = 4.0          # 1/s, yaw-rate error -> angular acceleration
    max_yaw_rate: float = 0.2           # rad/s; 2 x 90 N x 0.259 m = 47 N m turns at ~0.27
    line_of_sight_radius: float = 1.0   # m: head for the goal beyond, hold the heading within
    rcond: float = 1e-3                 # relative cut-off of B's singular values

    def __post_init__(self) -> None:
        """Validate: every gain and limit finite and > 0 (rcond in (0, 1))."""
        for name in ('position_gain', 'velocity_gain', 'max_speed', 'max_vertical_speed',
                     'heading_gain', 'yaw_rate_gain', 'max_yaw_rate', 'line_of_sight_radius',
                     'rcond'):
            object.__setattr__(self, name, positive(getattr(self, name), name))
        if self.rcond >= 1.0:
            raise ValueError(f'rcond: must be < 1, got {self.rcond}')


def _wrap_angle(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class NominalController:
    """
    Go-to-point PD / line-of-sight controller with pseudo-inverse thruster allocation.

    usable_mask: thrusters the allocation may use (default all); the others get exactly 0.
    thrust_gain: the thrust factor the controller assumes per thruster (efficiency, negative
        where inverted; default 1): the allocation uses the columns of B scaled by it.
    The controller keeps one piece of state, the heading held near the goal; reset() clears it.
    """

    def __init__(self, vehicle: VehicleConfig, usable_mask: np.ndarray | None = None,
                 gains: NominalGains | None = None,
                 thrust_gain: np.ndarray | None = None) -> None:
        n = vehicle.thruster_count
        self.vehicle = vehicle
        self.gains = NominalGains() if gains is None else gains
        if not isinstance(self.gains, NominalGains):
            raise ValueError(f'gains: expected NominalGains, got {type(self.gains).__name__}')
        mask = np.ones(n, dtype=bool) if usable_mask is None else np.asarray(usable_mask)
        if mask.shape != (n,):
            raise ValueError(f'usable_mask: expected {n} entries, got shape {mask.shape}')
        gain = np.ones(n) if thrust_gain is None else np.asarray(thrust_gain, dtype=float)
        if gain.shape != (n,) or not np.all(np.isfinite(gain)):
            raise ValueError(f'thrust_gain: expected {n} finite numbers, got {thrust_gain!r}')
        # A thruster with zero gain gives no thrust: leave it out like a masked one.
        self.usable_mask = np.asarray(mask, dtype=bool) & (gain != 0.0)
        self.usable_mask.setflags(write=False)
        self.thrust_gain = gain

        self._levels = vehicle.attitude_hold.active
        self._axes = CONTROLLED_AXES + ATTITUDE_AXES if self._levels else CONTROLLED_AXES
        names = AXIS_NAMES + ATTITUDE_NAMES if self._levels else AXIS_NAMES
        columns = np.flatnonzero(self.usable_mask)
        allocation = vehicle.thruster_allocation[list(self._axes)][:, columns] * \
            gain[columns]
        reachable = np.linalg.norm(allocation, axis=1) > 1e-9 if columns.size else \
            np.zeros(len(self._axes), dtype=bool)
        self.reachable_axes = tuple(names[i] for i in np.flatnonzero(reachable))
        self._reachable = reachable
        self._columns = columns
        self._pinv = np.linalg.pinv(allocation, rcond=self.gains.rcond) if columns.size else \
            np.zeros((0, len(self._axes)))

        max_thrust = vehicle.max_thrust
        # Force limits of each thruster at its command limits (f = T |c| c, T the forward or
        # the reverse thrust).
        self._force_min = -vehicle.reverse_thrust * vehicle.command_min ** 2
        self._force_max = max_thrust * vehicle.command_max ** 2
        # The velocity loop runs on the four controlled axes; K and M, for a vehicle that
        # levels, are the vertical hold's PD moments at the group's authority (wrench()).
        mass = np.diag(vehicle.mass_matrix)
        self._mass = mass[list(CONTROLLED_AXES)]
        self._linear_damping = np.asarray(vehicle.linear_damping)[list(CONTROLLED_AXES)]
        self._quadratic_damping = np.asarray(vehicle.quadratic_damping)[list(CONTROLLED_AXES)]
        self._loop_gains = np.array([self.gains.velocity_gain] * 3 + [self.gains.yaw_rate_gain])
        if self._levels:
            vertical = [j for j in vehicle.indices_in_group('vertical') if self.usable_mask[j]]
            self._attitude_authority = np.abs(vertical_wrench(vehicle, vertical, gain)[1:]).sum(
                axis=1)
        self._held_heading: float | None = None

    @classmethod
    def for_faults(cls, vehicle: VehicleConfig, faults: FaultState,
                   gains: NominalGains | None = None) -> 'NominalController':
        """
        Return the re-allocation baseline for known faults: controllable thrusters only.

        Dead and stuck thrusters are left out; partial and inverted ones stay in with their
        thrust gain. A stuck thruster's thrust is not compensated (it acts as a disturbance).
        Kept as it was (the demo's baseline (b)): from rest with a surge thruster dead, its
        least squares over (X, Y, N) trades the surge demand against the yaw demand and it
        parks 2 to 10 m off (issues #10, #16). feedback.ReallocationFeedback is the law that
        reaches the goal there (position first, the heading in the null space).
        """
        if faults.thruster_count != vehicle.thruster_count:
            raise ValueError(f'fault state has {faults.thruster_count} thrusters, vehicle '
                             f'{vehicle.thruster_count}')
        return cls(vehicle, faults.controllable(), gains, faults.thrust_gain())

    def reset(self) -> None:
        """Forget the heading held near the goal (call on a new goal or a restart)."""
        self._held_heading = None

    def _check(self, state: np.ndarray, goal: np.ndarray) -> tuple:
        state = np.asarray(state, dtype=float)
        goal = np.asarray(goal, dtype=float)
        size = dynamics.state_size(self.vehicle.thruster_count)
        if state.shape != (size,) or not np.all(np.isfinite(state)):
            raise ValueError(f'state: expected {size} finite numbers, got shape {state.shape}')
        if goal.shape != (3,) or not np.all(np.isfinite(goal)):
            raise ValueError(f'goal: expected 3 finite numbers (x, y, z NED), got {goal!r}')
        return state, goal

    def desired_velocity(self, state: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Return the guidance's body velocity setpoint (u, v, w, r) for a state and goal."""
        state, goal = self._check(state, goal)
        return self._desired_velocity(state, goal, self._rotation(state))

    @staticmethod
    def _rotation(state: np.ndarray) -> np.ndarray:
        q = state[dynamics.STATE_QUATERNION]
        return dynamics.quaternion_to_rotation(q / np.linalg.norm(q))

    def _desired_velocity(self, state: np.ndarray, goal: np.ndarray,
                          rotation: np.ndarray) -> np.ndarray:
        g = self.gains
        yaw = math.atan2(rotation[1, 0], rotation[0, 0])
        error_ned = goal - state[dynamics.STATE_POSITION]
        distance = float(np.hypot(error_ned[0], error_ned[1]))
        error_body = rotation.T @ error_ned

        if distance > 2.0 * g.line_of_sight_radius:
            self._held_heading = None
        if self._held_heading is None and distance <= g.line_of_sight_radius:
            self._held_heading = yaw
        if self._held_heading is None:
            # Line of sight: head for the goal, surge only, slower while the heading is off.
            heading = math.atan2(error_ned[1], error_ned[0])
            heading_error = _wrap_angle(heading - yaw)
            speed = min(g.max_speed, g.position_gain * distance)
            horizontal = np.array([speed * max(math.cos(heading_error), 0.0), 0.0])
        else:
            heading_error = _wrap_angle(self._held_heading - yaw)
            horizontal = g.position_gain * error_body[:2]
            norm = float(np.linalg.norm(horizontal))
            if norm > g.max_speed:
                horizontal *= g.max_speed / norm
        vertical = float(np.clip(g.position_gain * error_body[2], -g.max_vertical_speed,
                                 g.max_vertical_speed))
        yaw_rate = float(np.clip(g.heading_gain * heading_error, -g.max_yaw_rate,
                                 g.max_yaw_rate))
        return np.array([horizontal[0], horizontal[1], vertical, yaw_rate])

    def wrench(self, state: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """
        Return the desired body forces and yaw moment [X, Y, Z, N]; 0 on unreachable axes.

        For a vehicle with an attitude hold also the roll and pitch moments [..., K, M].
        """
        state, goal = self._check(state, goal)
        rotation = self._rotation(state)
        desired = self._desired_velocity(state, goal, rotation)
        nu = state[dynamics.STATE_VELOCITY][list(CONTROLLED_AXES)]
        tau = self._mass * self._loop_gains * (desired - nu) + \
            (self._linear_damping + self._quadratic_damping * np.abs(desired)) * desired + \
            self._restoring(rotation)
        if self._levels:
            moments = self._attitude_authority * vertical_demands(self.vehicle, state, goal[2])[1:]
            tau = np.concatenate([tau, moments])
        return np.where(self._reachable, tau, 0.0)

    def _restoring(self, rotation: np.ndarray) -> np.ndarray:
        """Return g(eta) on the controlled axes (dynamics.restoring_forces, without np.cross)."""
        down = rotation[2]   # R^T e_z: the NED down axis in body coordinates
        f_g = self.vehicle.weight * down
        f_b = -self.vehicle.buoyancy * down
        r_g, r_b = self.vehicle.center_of_gravity, self.vehicle.center_of_buoyancy
        yaw_moment = r_g[0] * f_g[1] - r_g[1] * f_g[0] + r_b[0] * f_b[1] - r_b[1] * f_b[0]
        force = f_g + f_b
        return -np.array([force[0], force[1], force[2], yaw_moment])

    def allocate(self, wrench: np.ndarray) -> np.ndarray:
        """Return the normalised thruster commands that best give a wrench (X, Y, Z, N[, K, M])."""
        wrench = np.asarray(wrench, dtype=float)
        if wrench.shape != (len(self._axes),) or not np.all(np.isfinite(wrench)):
            raise ValueError(f'wrench: expected {len(self._axes)} finite numbers, got '
                             f'{wrench!r}')
        forces = np.zeros(self.vehicle.thruster_count)
        forces[self._columns] = self._pinv @ np.where(self._reachable, wrench, 0.0)
        forces = np.clip(forces, self._force_min, self._force_max)
        command = dynamics.command_for_thrust(forces, self.vehicle.max_thrust,
                                              self.vehicle.reverse_thrust)
        command = np.clip(command, self.vehicle.command_min, self.vehicle.command_max)
        return np.where(self.usable_mask, command, 0.0)

    def command(self, state: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Return the normalised thruster commands driving the vehicle from state to goal."""
        return self.allocate(self.wrench(state, goal))
