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
The vertical group's hold: depth, and roll and pitch where the vehicle needs it (issue #29).

Each controllable vertical thruster j flies u_j = G[j] . (d_z, d_roll, d_pitch), three PD
demands in command units: d_z = -kp (z - z_ref) - kd w (the depth hold, VehicleConfig.depth_hold),
d_roll = -kp_roll phi - kd_roll p and d_pitch = -kp_pitch theta - kd_pitch q (its attitude_hold).
G (vertical_gains) is the vertical group's allocation of those demands:
- without an attitude hold (the Girona 500: its metacentric height keeps it level), G's depth
  column is each thruster's sign (its direction's z, reversed when it is inverted) and the
  others are 0: u_j = sign_j d_z, the depth hold of every release before issue #29, bit for bit;
- with one, the (Z, K, M) rows of B times each thruster's thrust gain (fault efficiency, negative
  when inverted, times its maximum thrust) map the commands to a wrench A u; G = pinv(W A) W D,
  with D = diag(A s, |A_K| sum, |A_M| sum): d_z asks for the heave the depth hold gave before
  (all thrusters at sign_j d_z), d_roll and d_pitch for that fraction of the group's roll and
  pitch authority. W = diag(HEAVE_PRIORITY, 1, 1) weighs the depth first where the thrusters
  left cannot give all three (one vertical failed of four: three are left, which still can;
  two left: depth, then what roll and pitch they can). A failed (uncontrollable) thruster's
  row of G is 0.
The kernels fly the same law (_kernel_passes.vertical_hold_pass) from the same G; tests hold them
to this scalar reference.
"""

import math

from auv_fault_recovery.core.model import dynamics, FaultState, VehicleConfig
import numpy as np

# The depth's weight against roll and pitch where the vertical thrusters left cannot give all
# three: a vehicle off its depth by metres is lost to the mission, a few degrees of tilt is not.
HEAVE_PRIORITY = 10.0
# (Z, K, M): the rows of the 6-DOF wrench the vertical group acts on.
VERTICAL_ROWS = (2, 3, 4)

_cache: dict = {}


def depth_signs(vehicle: VehicleConfig, faults: FaultState) -> np.ndarray:
    """Return each thruster's depth-hold sign: its direction's z, reversed when inverted."""
    return np.array([math.copysign(1.0, t.direction[2]) * (-1.0 if inverted else 1.0)
                     for t, inverted in zip(vehicle.thrusters, faults.inverted)])


def vertical_wrench(vehicle: VehicleConfig, group: list, thrust_gain: np.ndarray) -> np.ndarray:
    """
    Return the (Z, K, M) wrench per unit command of the vertical thrusters `group`, (3, m).

    thrust_gain (n,): each thruster's known gain (fault efficiency, negative when inverted).
    The hold is linear in the commands, the thrust is not: a thruster's mean of its forward
    and reverse thrust is its authority here.
    """
    mean_thrust = 0.5 * (vehicle.max_thrust + vehicle.reverse_thrust)
    return vehicle.thruster_allocation[list(VERTICAL_ROWS)][:, group] * \
        (np.asarray(thrust_gain) * mean_thrust)[group]


def vertical_gains(vehicle: VehicleConfig, faults: FaultState) -> np.ndarray:
    """Return G (n, 3): each thruster's command per unit depth, roll and pitch demand."""
    key = (id(vehicle), faults)
    found = _cache.get(key)
    if found is not None and found[0] is vehicle:
        return found[1]
    n = vehicle.thruster_count
    gains = np.zeros((n, 3))
    controllable = faults.controllable()
    group = [j for j in vehicle.indices_in_group('vertical') if controllable[j]]
    signs = depth_signs(vehicle, faults)
    if not vehicle.attitude_hold.active:
        gains[group, 0] = signs[group]
    elif group:
        wrench = vertical_wrench(vehicle, group, faults.thrust_gain())
        heave = float(wrench[0] @ signs[group])
        demand = np.diag([heave, np.abs(wrench[1]).sum(), np.abs(wrench[2]).sum()])
        weight = np.diag([HEAVE_PRIORITY, 1.0, 1.0])
        gains[group] = np.linalg.pinv(weight @ wrench, rcond=1e-9) @ weight @ demand
    gains.setflags(write=False)
    if len(_cache) > 64:
        _cache.clear()
    _cache[key] = (vehicle, gains)
    return gains


def vertical_demands(vehicle: VehicleConfig, state: np.ndarray, z_ref: float) -> np.ndarray:
    """Return (d_z, d_roll, d_pitch), the PD demands of a state (the module docstring)."""
    depth = vehicle.depth_hold
    d_z = -depth.kp * (state[2] - z_ref) - depth.kd * state[9]
    if not vehicle.attitude_hold.active:
        return np.array([d_z, 0.0, 0.0])
    kp_roll, kd_roll, kp_pitch, kd_pitch = vehicle.attitude_hold.gains
    roll, pitch, _ = dynamics.quaternion_to_euler(state[dynamics.STATE_QUATERNION])
    return np.array([d_z, -kp_roll * roll - kd_roll * state[10],
                     -kp_pitch * pitch - kd_pitch * state[11]])


def vertical_hold_command(vehicle: VehicleConfig, faults: FaultState, thruster: int,
                          state: np.ndarray, z_ref: float) -> float:
    """Return one thruster's vertical-hold command (0 for one outside the vertical group)."""
    row = vertical_gains(vehicle, faults)[thruster]
    demands = vertical_demands(vehicle, state, z_ref)
    if not vehicle.attitude_hold.active:
        # The depth term alone, as the kernels and every release before issue #29 compute it.
        return float(row[0] * demands[0])
    return float(row @ demands)


def tilt_and_depth_error(states: np.ndarray, z_ref: float) -> tuple:
    """
    Return (max tilt, deg; max depth error, m) of trajectories (..., K + 1, state size).

    The tilt of a state is the larger of |roll| and |pitch|; the depth error |z - z_ref|. Both
    are maxima over the steps (the axis before the state's), one per trajectory: what a planar
    final error cannot show, a plan or flight that rolled over or left its depth (issue #29).
    """
    states = np.asarray(states, dtype=float)
    euler = dynamics.quaternion_to_euler(states[..., dynamics.STATE_QUATERNION])
    tilt = np.degrees(np.abs(euler[..., :2]).max(axis=(-1, -2)))
    depth = np.abs(states[..., 2] - z_ref).max(axis=-1)
    return tilt, depth


def vertical_hold_limits(vehicle: VehicleConfig, faults: FaultState) -> str:
    """
    Return what the vertical thrusters left give up, in words ('' when they hold everything).

    The hold's priority (module docstring): depth first, then roll and pitch as far as the
    thrusters left can. Said in the plan (recovery/plan's `vertical_hold`), so that an operator
    knows, e.g., that with two verticals of four gone the vehicle keeps its depth and tilts.
    """
    controllable = faults.controllable()
    group = [j for j in vehicle.indices_in_group('vertical') if controllable[j]]
    if not group:
        return 'no vertical thruster left: depth and attitude are left to buoyancy'
    rows = VERTICAL_ROWS if vehicle.attitude_hold.active else VERTICAL_ROWS[:1]
    wrench = vehicle.thruster_allocation[list(rows)][:, group]
    if np.linalg.matrix_rank(wrench, tol=1e-9) == len(rows):
        return ''
    return (f'{len(group)} vertical thruster(s) left cannot hold depth, roll and pitch '
            'together: depth first, roll and pitch as far as they can')
