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

"""Small helpers shared by the core tests (no ROS)."""

import math
from typing import Callable

from auv_fault_recovery.core.model import dynamics, FaultState, VehicleConfig
from auv_fault_recovery.core.sim import simulate_step
import numpy as np

# Kernel against scalar reference: what the two paths' rounding (fastmath) leaves.
KERNEL_TOLERANCE = {'rtol': 1e-9, 'atol': 1e-9}

# Thruster order of the bundled config (config/girona500.yaml).
SURGE_PORT, SURGE_STARBOARD, HEAVE_BOW, HEAVE_STERN, SWAY = range(5)


def simulate(vehicle: VehicleConfig, faults: FaultState, state: np.ndarray,
             command: Callable[[int], np.ndarray] | np.ndarray, steps: int,
             dt: float = 0.1) -> np.ndarray:
    """
    Run simulate_step `steps` times; return the (steps + 1, state size) trajectory.

    command: a fixed command vector, or a function of the step index returning one.
    """
    states = [np.asarray(state, dtype=float)]
    for k in range(steps):
        u = command(k) if callable(command) else command
        states.append(simulate_step(vehicle, faults, states[-1], np.asarray(u, dtype=float), dt))
    return np.array(states)


def mirror_state(state: np.ndarray) -> np.ndarray:
    """
    Return the state mirrored in the body's x-z plane (port <-> starboard).

    Position y, roll, yaw, v, p and r change sign; the quaternion of (-phi, theta, -psi) is
    (w, -x, y, -z).
    """
    mirrored = np.array(state, dtype=float)
    mirrored[..., 1] *= -1.0
    mirrored[..., 4] *= -1.0
    mirrored[..., 6] *= -1.0
    for index in (8, 10, 12):
        mirrored[..., index] *= -1.0
    return mirrored


def mechanical_energy(vehicle: VehicleConfig, state: np.ndarray) -> float:
    """
    Return kinetic (body and added mass) plus potential energy of weight and buoyancy.

    NED, z down: weight W at the CoG has potential -W z_G, buoyancy B at the CoB +B z_B.
    """
    nu = state[dynamics.STATE_VELOCITY]
    rotation = dynamics.quaternion_to_rotation(state[dynamics.STATE_QUATERNION])
    z_g = state[2] + (rotation @ np.array(vehicle.center_of_gravity))[2]
    z_b = state[2] + (rotation @ np.array(vehicle.center_of_buoyancy))[2]
    kinetic = 0.5 * nu @ vehicle.mass_matrix @ nu
    return float(kinetic - vehicle.weight * z_g + vehicle.buoyancy * z_b)


def assert_open_loop_kernel_is_the_reference(setup, thetas: np.ndarray, noise: np.ndarray):
    """Assert the batched rollout's states, commands and costs are the scalar reference's."""
    from auv_fault_recovery.core.sim import batched_rollout, reference_rollout
    batched = batched_rollout(setup, thetas, noise, record=True)
    for i in range(len(thetas)):
        reference = reference_rollout(setup, thetas[i], noise[i])
        np.testing.assert_allclose(batched.states[i], reference.states, **KERNEL_TOLERANCE)
        np.testing.assert_allclose(batched.commands[i], reference.commands, **KERNEL_TOLERANCE)
        np.testing.assert_allclose(batched.cost[i], reference.cost, **KERNEL_TOLERANCE)
    return batched


def assert_feedback_kernel_is_the_reference(setup, law, noise: np.ndarray) -> None:
    """Assert the batched feedback rollout's states are the scalar reference's, run by run."""
    from auv_fault_recovery.core.control import batched_feedback_rollout, \
        feedback_reference_rollout
    batched = batched_feedback_rollout(setup, law, noise, record=True)
    for i in range(len(noise)):
        reference = feedback_reference_rollout(setup, law, noise[i])
        np.testing.assert_allclose(batched.states[i], reference.states, **KERNEL_TOLERANCE)


def smooth_commands(vehicle: VehicleConfig, seed: int, low: float = 0.3,
                    signs: np.ndarray | None = None) -> Callable[[float], np.ndarray]:
    """Return c(t): every thruster between `low` and its limit, varying smoothly, fixed sign."""
    n = vehicle.thruster_count
    rng = np.random.default_rng(seed)
    sign = rng.choice([-1.0, 1.0], n) if signs is None else np.asarray(signs, dtype=float)
    limit = np.where(sign > 0, vehicle.command_max, -vehicle.command_min)
    omega = rng.uniform(0.5, 1.5, n)
    phase = rng.uniform(0.0, 2.0 * math.pi, n)

    def command(t: float) -> np.ndarray:
        return sign * (low + (limit - low) * (0.5 + 0.5 * np.sin(omega * t + phase)))
    return command
