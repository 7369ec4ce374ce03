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
Beyond the paper: receding-horizon replanning, warm starts and a library of plans.

The paper executes one open-loop plan. Here a running plan can be replaced by a new one planned
from the current state with the remaining horizon (never less than a minimum), started from the
state the model predicts under the running plan at the moment the new one takes over, so the
hand-over is bumpless: the commands follow the old plan up to the switch and the new plan from
its first step on, with nothing in between.

Warm starts: the running plan shifted in time, refitted on the new horizon's basis by least
squares (the two Fourier bases differ when the horizon changes), and earlier plans for the same
fault signature and a similar goal relative to the vehicle (PlanLibrary) seed the population.
"""

from dataclasses import dataclass, field
import math

from auv_fault_recovery.core import dynamics
from auv_fault_recovery.core.faults import FaultState
from auv_fault_recovery.core.policy import FourierBasis
from auv_fault_recovery.core.rollout import hold_commands, RolloutSetup, simulate_step
from auv_fault_recovery.core.vehicle import VehicleConfig
import numpy as np


def plan_commands(vehicle: VehicleConfig, faults: FaultState, driven: tuple, basis: FourierBasis,
                  theta: np.ndarray, t: float, state: np.ndarray, z_ref: float) -> np.ndarray:
    """Return the full command vector of a plan at plan time t: policy, depth hold, zeros."""
    command = hold_commands(vehicle, faults, state, z_ref)
    if driven and 0.0 <= t < basis.horizon:
        raw = basis.commands(np.asarray(theta).reshape(len(driven), basis.size),
                             np.array([t]))[0]
        command[list(driven)] = np.clip(raw, vehicle.command_min[list(driven)],
                                        vehicle.command_max[list(driven)])
    return command


def predict_under_plan(setup: RolloutSetup, theta: np.ndarray, state: np.ndarray,
                       plan_time: float, duration: float) -> np.ndarray:
    """Return the state after `duration` s flying a plan from plan time `plan_time` on."""
    basis = setup.basis
    z_ref = setup.start[2]
    steps = max(0, int(round(duration / setup.dt)))
    for k in range(steps):
        command = plan_commands(setup.vehicle, setup.faults, setup.driven, basis, theta,
                                plan_time + k * setup.dt, state, z_ref)
        state = simulate_step(setup.vehicle, setup.faults, state, command, setup.dt)
    return state


def remaining_horizon(horizon: float, elapsed: float, dt: float, minimum: float) -> float:
    """Return the horizon of a replan: what is left of the plan, at least `minimum`, in dt."""
    left = max(horizon - elapsed, minimum)
    return max(dt, math.floor(left / dt + 1e-9) * dt)


def shifted_warm_start(setup: RolloutSetup, theta: np.ndarray, shift: float,
                       new_setup: RolloutSetup) -> np.ndarray:
    """
    Return parameters on new_setup's basis whose commands follow the old plan from `shift` on.

    Per driven thruster, least squares of theta_new^T phi_new(tau) on u_old(tau + shift) over
    the new horizon's steps; thrusters the old plan did not drive start at 0. Clipped to the
    new bounds.
    """
    tau = new_setup.step_times()
    phi_new = new_setup.features()
    old_basis = setup.basis
    old_theta = np.asarray(theta).reshape(len(setup.driven), old_basis.size)
    rows = []
    for j in new_setup.driven:
        if j in setup.driven:
            u_old = old_basis.commands(old_theta[[setup.driven.index(j)]],
                                       np.minimum(tau + shift, setup.horizon))[:, 0]
            fitted, *_ = np.linalg.lstsq(phi_new, u_old, rcond=None)
        else:
            fitted = np.zeros(new_setup.basis.size)
        rows.append(fitted)
    bounds = new_setup.parameter_bounds()
    return np.clip(np.concatenate(rows), bounds[:, 0], bounds[:, 1])


def relative_goal(state: np.ndarray, target) -> np.ndarray:
    """Return the target in the vehicle's heading frame (forward, starboard), m."""
    yaw = dynamics.quaternion_to_euler(state[dynamics.STATE_QUATERNION])[2]
    offset = np.asarray(target, dtype=float)[:2] - state[:2]
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * offset[0] + s * offset[1], -s * offset[0] + c * offset[1]])


@dataclass
class PlanLibrary:
    """
    Earlier plans keyed by fault signature, looked up by the goal relative to the vehicle.

    An entry is reused when its fault signature, horizon and basis order match and its relative
    goal is within `radius_m`; the nearest come first. Bounded: the oldest go first; capacity 0
    keeps nothing.
    """

    capacity: int = 50
    radius_m: float = 1.0
    entries: list = field(default_factory=list)

    def add(self, setup: RolloutSetup, theta: np.ndarray) -> None:
        """Store a plan's parameters under its fault signature and relative goal."""
        if self.capacity <= 0:
            return
        self.entries.append((setup.faults.signature(), setup.horizon, setup.basis_order,
                             tuple(setup.driven), relative_goal(np.array(setup.start),
                                                                setup.target),
                             np.array(theta, dtype=float)))
        del self.entries[:-self.capacity]

    def lookup(self, setup: RolloutSetup, count: int = 5) -> np.ndarray:
        """Return up to `count` stored parameter vectors for a problem like `setup`."""
        goal = relative_goal(np.array(setup.start), setup.target)
        matches = []
        for signature, horizon, order, driven, entry_goal, theta in self.entries:
            if (signature, order, driven) != (setup.faults.signature(), setup.basis_order,
                                              tuple(setup.driven)):
                continue
            if abs(horizon - setup.horizon) > 1e-9:
                continue
            distance = float(np.linalg.norm(entry_goal - goal))
            if distance <= self.radius_m:
                matches.append((distance, theta))
        matches.sort(key=lambda item: item[0])
        if not matches:
            return np.empty((0, setup.parameter_count))
        return np.array([theta for _, theta in matches[:count]])
