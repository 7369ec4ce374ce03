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
Rollouts of time-dependent policies: a scalar reference and the batched fast path.

One rollout step, in order (t_k = k dt):
  1. commands: the policy theta_j^T phi(t_k) on the driven thrusters, clipped to their command
     limits (RolloutSetup.driven_commands: what the recovery node publishes), the depth-hold PD
     law on the other controllable vertical thrusters (they keep the depth planning started
     at), 0 on the rest; then Gaussian command noise, if any, on every thruster (paper,
     Sec. IV-C). The paper added the noise to the raw policy output, so that noise on a
     command past its limit had no effect (the bias of its Sec. V); the node never sends such a
     command, and the vehicle's noise acts on the one it sends: on a saturated thruster it
     lowers the thrust half the time. Noise on the raw output hid that from the noisy runs
     where it matters most (a DE plan for a sway thruster stuck at 0.3, goal 3 m ahead, asks
     beyond the surge limits on 82 % of its steps, by 0.15 on average);
  2. saturation at each thruster's command limits (the driver clips);
  3. faults: a stuck rotor follows its stuck command whatever is asked;
  4. rotor lag: exact zero-order-hold step of the first-order lag;
  5. thrust f_j = alpha_j sign_j max_thrust_j |s_j| s_j and tau = B f;
  6. semi-implicit Euler: nu_{k+1} from (M + dt D(nu_k)) nu_{k+1} = M nu_k + dt (tau - C nu_k
     - g(eta_k)) (damping implicit, see dynamics.velocity_step), then eta_{k+1} from nu_{k+1}
     (position by R(q_k), quaternion by 1/2 T(q_k) omega, renormalised). In a current
     (RolloutSetup.current, plus a run's own in a ModelPerturbation) nu stays the velocity over
     ground and the added-mass, damping and M_A nu_c_dot terms see nu - nu_c
     (dynamics.velocity_step); a perturbation also scales the run's damping, thrust and added
     mass (uncertainty.perturbed_vehicle).

Cost, the paper's eq. (2) with the sum over steps weighted by dt (a Riemann sum, so that J does
not depend on the step size; with dt = 0.1 s it is the paper's sum scaled by 0.1):
  J = sum_{k < K} ||p_k - p_d|| dt + w ||v_K - v_d||,  p, v horizontal (x, y) in NED.
The paper does not state w. With w = 50 s a final speed of 2 cm/s costs as much as being 1 m
off for one second; on the default scenario the island bests ended a median 0.05 m from the
target with w = 50 s against 0.08 m with w = 10 s (700 generations, 4 seeds x 5 islands):
the vehicle is asked to stop at the target, not to sail through it.
"""

import math

from auv_fault_recovery.core.model import dynamics, FaultState, ModelPerturbation, \
    perturbed_vehicle, VehicleConfig
# The shared types live in rollout_setup (the kernels import them from there); re-exported.
from auv_fault_recovery.core.sim.rollout_setup import initial_state  # noqa: F401
from auv_fault_recovery.core.sim.rollout_setup import ROLE_DEPTH_HOLD, ROLE_DRIVEN
from auv_fault_recovery.core.sim.rollout_setup import ROLE_IDLE  # noqa: F401
from auv_fault_recovery.core.sim.rollout_setup import RolloutResult, RolloutSetup
from auv_fault_recovery.core.sim.vertical_hold import vertical_hold_command
import numpy as np


def horizontal_velocity(state: np.ndarray) -> np.ndarray:
    """Return the NED (x, y) velocity of one or more states, shape (..., 2)."""
    state = np.asarray(state)
    q = state[..., 3:7]
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    u, v, ww = state[..., 7], state[..., 8], state[..., 9]
    north = (1 - 2 * (y * y + z * z)) * u + 2 * (x * y - z * w) * v + 2 * (x * z + y * w) * ww
    east = 2 * (x * y + z * w) * u + (1 - 2 * (x * x + z * z)) * v + 2 * (y * z - x * w) * ww
    return np.stack([north, east], axis=-1)


def horizontal_rank(vehicle: VehicleConfig, thrusters) -> int:
    """Return the rank of the (X, Y, N) rows of B over the given thrusters."""
    if len(thrusters) == 0:
        return 0
    planar = vehicle.thruster_allocation[[0, 1, 5]][:, list(thrusters)]
    return int(np.linalg.matrix_rank(planar, tol=1e-9))


def thruster_forces(vehicle: VehicleConfig, faults: FaultState,
                    rotor_speeds: np.ndarray) -> np.ndarray:
    """Return each thruster's thrust (N) at the given rotor speeds, faults applied."""
    return faults.thrust_gain() * dynamics.thrust_from_rotor_speed(
        np.asarray(rotor_speeds, dtype=float), vehicle.max_thrust, vehicle.reverse_thrust)


def saturate(vehicle: VehicleConfig, faults: FaultState, command: np.ndarray) -> np.ndarray:
    """Return the command the rotors follow: clipped at the limits, stuck rotors stuck."""
    applied = np.clip(command, vehicle.command_min, vehicle.command_max)
    stuck = faults.stuck_mask()
    return np.where(stuck, np.nan_to_num(faults.stuck_values()), applied)


def simulate_step(vehicle: VehicleConfig, faults: FaultState, state: np.ndarray,
                  command: np.ndarray, dt: float, current_ned: np.ndarray | None = None,
                  rotation_out: list | None = None) -> np.ndarray:
    """
    Advance one vehicle by one step of `dt` under a (noisy) command; return the new state.

    This is the readable reference of the batched kernel (steps 2-6 of the module docstring).
    current_ned: optional constant water current (north, east, down) in m/s.
    """
    n = vehicle.thruster_count
    applied = saturate(vehicle, faults, command)
    rotors = state[dynamics.STATE_ROTOR_OFFSET:]
    rotors = rotors + dynamics.rotor_lag_gain(dt, vehicle.thruster_time_constant) * \
        (applied - rotors)
    tau = vehicle.thruster_allocation @ thruster_forces(vehicle, faults, rotors)
    q = state[dynamics.STATE_QUATERNION]
    rotation = dynamics.quaternion_to_rotation(q)
    restoring = dynamics.restoring_forces(
        rotation, vehicle.weight, vehicle.buoyancy, np.array(vehicle.center_of_gravity),
        np.array(vehicle.center_of_buoyancy))
    nu = state[dynamics.STATE_VELOCITY]
    current_body = None if current_ned is None else rotation.T @ np.asarray(current_ned)
    nu_next = dynamics.velocity_step(vehicle, nu, tau, restoring, dt, current_body)
    position = state[dynamics.STATE_POSITION] + dt * rotation @ nu_next[:3]
    q_next = q + dt * dynamics.quaternion_rates(q, nu_next[3:])
    q_next = q_next / np.linalg.norm(q_next)
    new_state = np.concatenate([position, q_next, nu_next, rotors])
    if new_state.shape != (dynamics.state_size(n),):
        raise ValueError('state has the wrong size for this vehicle')
    return new_state


def depth_hold_law(vehicle: VehicleConfig, faults: FaultState, thruster: int,
                   state: np.ndarray, z_ref: float) -> float:
    """
    Return one vertical thruster's hold command: z at z_ref, and level where the vehicle says.

    vertical_hold.py: the depth hold signed by the thruster's direction (an inverted thruster,
    which the model knows, flown reversed, or the PD law becomes positive feedback on depth),
    plus roll and pitch for a vehicle with an attitude hold.
    """
    return vertical_hold_command(vehicle, faults, thruster, state, z_ref)


def depth_hold_command(setup: RolloutSetup, state: np.ndarray, thruster: int) -> float:
    """Return the depth-hold command of one vertical thruster in a rollout (z_ref = start)."""
    return depth_hold_law(setup.vehicle, setup.faults, thruster, state, setup.start[2])


def hold_commands(vehicle: VehicleConfig, faults: FaultState, state: np.ndarray,
                  z_ref: float) -> np.ndarray:
    """Return the safe hold: depth hold on the controllable vertical thrusters, 0 elsewhere."""
    command = np.zeros(vehicle.thruster_count)
    controllable = faults.controllable()
    for j in vehicle.indices_in_group('vertical'):
        if controllable[j]:
            command[j] = depth_hold_law(vehicle, faults, j, state, z_ref)
    return command


def run_model(setup: RolloutSetup, perturbation: ModelPerturbation | None = None) -> tuple:
    """
    Return (vehicle, current_ned) one run flies: the setup's model, perturbed, in its water.

    perturbation: None or a single run (ModelPerturbation with S = 1, e.g. .row(i)).
    current_ned: setup.current plus the run's current, or None when that is zero.
    """
    current = np.array(setup.current, dtype=float)
    vehicle = setup.vehicle
    if perturbation is not None:
        if perturbation.runs != 1:
            raise ValueError(f'a single run needs a one-row perturbation, got '
                             f'{perturbation.runs} rows (use .row(i))')
        vehicle = perturbed_vehicle(vehicle, float(perturbation.damping_scale[0]),
                                    float(perturbation.thrust_scale[0]),
                                    float(perturbation.added_mass_scale[0]))
        current = current + perturbation.current_ned[0]
    return vehicle, (current if np.any(current != 0.0) else None)


def reference_rollout(setup: RolloutSetup, theta: np.ndarray, noise: np.ndarray | None = None,
                      perturbation: ModelPerturbation | None = None) -> RolloutResult:
    """
    Simulate one policy with a plain loop over time: the oracle of the batched path.

    noise: optional (K, n) command noise, added before saturation.
    perturbation: optional single-run model perturbation (S = 1, e.g. perturbation.row(i)):
        the run flies run_model(setup, perturbation), in setup.current plus its current.
    """
    n = setup.vehicle.thruster_count
    sent = setup.driven_commands(theta, setup.step_times())        # (K, driven), clipped

    def policy(k: int, state: np.ndarray) -> np.ndarray:
        command = np.zeros(n)
        for j in range(n):
            if setup.roles[j] == ROLE_DRIVEN:
                command[j] = sent[k, setup.driven.index(j)]
            elif setup.roles[j] == ROLE_DEPTH_HOLD:
                command[j] = depth_hold_command(setup, state, j)
        return command

    return loop_rollout(setup, policy, noise, perturbation)


def loop_rollout(setup: RolloutSetup, command_at, noise: np.ndarray | None = None,
                 perturbation: ModelPerturbation | None = None) -> RolloutResult:
    """
    Fly one run with a plain loop, step k commanded by command_at(k, state): the oracles' loop.

    Open-loop policies (reference_rollout) and feedback laws (feedback.py) share it, so the
    eq. (2) cost, the time to target and the recording are one piece of code.
    """
    vehicle, current = run_model(setup, perturbation)
    steps = setup.steps
    target = np.array(setup.target)
    state = np.array(setup.start)
    states = [state]
    applied = []
    cost = 0.0
    time_to_target = math.inf
    for k in range(steps):
        distance = float(np.linalg.norm(state[:2] - target))
        if distance <= setup.tolerance and math.isinf(time_to_target):
            time_to_target = k * setup.dt
        cost += distance * setup.dt
        command = command_at(k, state)
        if noise is not None:
            command = command + noise[k]
        applied.append(saturate(vehicle, setup.faults, command))
        state = simulate_step(vehicle, setup.faults, state, command, setup.dt, current)
        states.append(state)
    if np.linalg.norm(state[:2] - target) <= setup.tolerance and math.isinf(time_to_target):
        time_to_target = steps * setup.dt
    cost += setup.velocity_weight * float(np.linalg.norm(
        horizontal_velocity(state) - np.array(setup.target_velocity)))
    return RolloutResult(cost=np.float64(cost), time_to_target=np.float64(time_to_target),
                         final_state=state, states=np.array(states),
                         commands=np.array(applied))


def command_noise(setup: RolloutSetup, runs: int, sigma: float, seed: int) -> np.ndarray:
    """Return reproducible Gaussian command noise, shape (runs, K, n)."""
    if not (math.isfinite(sigma) and sigma >= 0.0):
        raise ValueError(f'noise sigma must be >= 0, got {sigma!r}')
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, sigma, size=(runs, setup.steps, setup.vehicle.thruster_count))


def batched_rollout(setup: RolloutSetup, thetas: np.ndarray, noise: np.ndarray | None = None,
                    record: bool = False,
                    perturbation: ModelPerturbation | None = None) -> RolloutResult:
    """
    Simulate S policies at once with the compiled kernel; same physics as the reference.

    thetas: (S, P). noise: optional (S, K, n). record: also return states and commands.
    perturbation: optional per-run model factors and current (S rows; uncertainty.py), the
    current added to setup.current; common random numbers across candidates by
    perturbation.tile. The kernel releases the GIL.
    """
    from auv_fault_recovery.core.sim import _open_loop_kernel  # numba loads on first use only
    return _open_loop_kernel.run(setup, thetas, noise, record, perturbation)
