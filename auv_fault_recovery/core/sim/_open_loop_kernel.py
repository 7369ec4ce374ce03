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
step is a sequence of passes over those rows (_kernel_passes: thruster_pass per thruster, then
rigid_body_pass), so that the inner loops run over candidates with no inner loop of their own
and the compiler vectorises them. The model's constant matrices are passed as tuples, so their
entries are loop-invariant scalars. The physics is exactly that of rollout.simulate_step (tests
hold the two to 1e-9); read that one first.
"""

from collections import OrderedDict
import threading
from typing import Any, Callable, Hashable

from auv_fault_recovery.core.model import dynamics, ModelPerturbation
from auv_fault_recovery.core.sim._kernel_passes import cost_pass, FASTMATH, final_velocity_cost
from auv_fault_recovery.core.sim._kernel_passes import noise_pass, PASSES_DIGEST, record_state
from auv_fault_recovery.core.sim._kernel_passes import rigid_body_pass, thruster_pass
from auv_fault_recovery.core.sim._kernel_passes import vertical_hold_pass
from auv_fault_recovery.core.sim.rollout_setup import ROLE_DEPTH_HOLD, ROLE_DRIVEN
from auv_fault_recovery.core.sim.rollout_setup import RolloutResult, RolloutSetup
from auv_fault_recovery.core.sim.vertical_hold import vertical_gains
import numba
import numpy as np


def _build_rollout(passes_digest: int):
    # A closure over the passes' digest, so that numba's cache notices an edit of
    # _kernel_passes.py (see its docstring).

    @numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH)
    def rollout_kernel(start, thetas_t, features, roles, param_offset, vertical_gain, command_lo,
                       command_hi, stuck, stuck_value, thrust_gain, reverse_gain, lag,
                       allocation_t, m_rb, added_mass, lin, quad, net_weight, moment_arm, kp, kd,
                       attitude_gain, attitude, dt, target, target_velocity, velocity_weight,
                       tolerance, noise, has_noise, thrust_scale, added_mass_scale,
                       damping_scale, current_ned, record,
                       recorded_states, recorded_commands, out_cost, out_time, out_final):
        if passes_digest == 0:        # never: keeps the digest in the closure (cache key)
            return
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
        current_n = np.ascontiguousarray(current_ned[0])
        current_e = np.ascontiguousarray(current_ned[1])
        current_d = np.ascontiguousarray(current_ned[2])
        commands = np.empty((n_thrusters, n_candidates))
        thrust = np.empty(n_candidates)
        tau = np.empty((6, n_candidates))
        cost = np.zeros(n_candidates)
        time_hit = np.full(n_candidates, np.inf)
        z_ref = start[2]
        tx, ty = target[0], target[1]

        for k in range(n_steps):
            # Cost and time to target on the state before the step.
            cost_pass(px, py, tx, ty, dt, tolerance, k * dt, cost, time_hit)
            if record:
                record_state(recorded_states, k, px, py, pz, qw, qx, qy, qz, u, v, w, p, q, r,
                             rotors)
            tau[:, :] = 0.0
            # Thrusters: command, noise, then saturation, faults, lag, thrust, wrench.
            for j in range(n_thrusters):
                # Rows indexed in place, never taken as views (see thruster_pass).
                if roles[j] == ROLE_DRIVEN:
                    offset = param_offset[j]
                    for s in range(n_candidates):
                        commands[j, s] = 0.0
                    for i in range(n_features):
                        phi = features[k, i]
                        for s in range(n_candidates):
                            commands[j, s] += thetas_t[offset + i, s] * phi
                    # Clipped before the noise, as the node sends it (rollout, step 1).
                    lo = command_lo[j]
                    hi = command_hi[j]
                    for s in range(n_candidates):
                        commands[j, s] = min(max(commands[j, s], lo), hi)
                elif roles[j] == ROLE_DEPTH_HOLD:
                    vertical_hold_pass(j, vertical_gain, kp, kd, attitude_gain, attitude, z_ref,
                                       pz, w, qw, qx, qy, qz, p, q, commands)
                else:
                    for s in range(n_candidates):
                        commands[j, s] = 0.0
            if has_noise:
                noise_pass(noise, k, commands)
            for j in range(n_thrusters):
                thruster_pass(commands, j, command_lo[j], command_hi[j], stuck[j],
                              stuck_value[j], thrust_gain[j], reverse_gain[j], thrust_scale, lag,
                              allocation_t, rotors, thrust, tau)
                if record:
                    for s in range(n_candidates):
                        recorded_commands[s, k, j] = commands[j, s]
            # Rigid-body dynamics, semi-implicit Euler.
            rigid_body_pass(dt, m_rb, added_mass, lin, quad, net_weight, moment_arm,
                            added_mass_scale, damping_scale, current_n, current_e, current_d,
                            tau, px, py, pz, qw, qx, qy, qz, u, v, w, p, q, r)

        # The final state can hit the target too; it carries no distance term.
        cost_pass(px, py, tx, ty, 0.0, tolerance, n_steps * dt, cost, time_hit)
        final_velocity_cost(qw, qx, qy, qz, u, v, w, target_velocity, velocity_weight, cost,
                            out_cost)
        for s in range(n_candidates):
            out_time[s] = time_hit[s]
        if record:
            record_state(recorded_states, n_steps, px, py, pz, qw, qx, qy, qz, u, v, w, p, q,
                         r, rotors)
        record_state(out_final.reshape((n_candidates, 1, out_final.shape[1])), 0, px, py, pz,
                     qw, qx, qy, qz, u, v, w, p, q, r, rotors)

    return rollout_kernel


_rollout = _build_rollout(PASSES_DIGEST)


def vehicle_constants(vehicle, faults) -> dict:
    """
    Return the passes' arguments that depend on the vehicle and its faults only, by name.

    vertical_gain (n, 3), kp, kd, attitude_gain (4,), attitude (bool): the vertical group's hold
    (vertical_hold.py); command_lo, command_hi (n,), stuck (n,) bool, stuck_value (n,),
    thrust_gain, reverse_gain (n,) (fault gain times the forward and the reverse thrust, N),
    allocation_t (n, 6) = B^T (row j is thruster_pass's allocation_column), m_rb (36-tuple),
    added_mass, lin, quad (6-tuples), net_weight (float), moment_arm (3-tuple): the arguments of
    _kernel_passes.thruster_pass and rigid_body_pass but the rotor lag, which depends on the step
    (dynamics.rotor_lag_gain).
    """
    rigid = vehicle.rigid_body_mass_matrix
    rigid = 0.5 * (rigid + rigid.T)
    if np.any(rigid[:3, :3] != np.diag(np.diag(rigid[:3, :3]))):
        raise ValueError('the kernel needs a diagonal translational mass block M11')
    r_g = np.array(vehicle.center_of_gravity)
    r_b = np.array(vehicle.center_of_buoyancy)
    return {
        # The vertical group's hold (vertical_hold.py): G, the depth and attitude gains.
        'vertical_gain': np.array(vertical_gains(vehicle, faults)),
        'kp': float(vehicle.depth_hold.kp),
        'kd': float(vehicle.depth_hold.kd),
        'attitude_gain': np.array(vehicle.attitude_hold.gains, dtype=float),
        'attitude': bool(vehicle.attitude_hold.active),
        'command_lo': np.array(vehicle.command_min),
        'command_hi': np.array(vehicle.command_max),
        'stuck': faults.stuck_mask(),
        'stuck_value': np.nan_to_num(faults.stuck_values()),
        'thrust_gain': faults.thrust_gain() * vehicle.max_thrust,
        'reverse_gain': faults.thrust_gain() * vehicle.reverse_thrust,
        'allocation_t': np.ascontiguousarray(vehicle.thruster_allocation.T),
        # M = M_RB + M_A with M_A diagonal (VehicleConfig.added_mass): the kernel scales M_A
        # per run (ModelPerturbation.added_mass_scale), so the two come apart.
        'm_rb': tuple(float(x) for x in rigid.ravel()),
        'added_mass': tuple(float(x) for x in vehicle.added_mass),
        'lin': tuple(float(x) for x in vehicle.linear_damping),
        'quad': tuple(float(x) for x in vehicle.quadratic_damping),
        # -g(eta) = [(W - B) k; (W r_g - B r_b) x k]: we pass W - B and W r_g - B r_b.
        'net_weight': vehicle.weight - vehicle.buoyancy,
        'moment_arm': tuple(float(x) for x in vehicle.weight * r_g - vehicle.buoyancy * r_b),
    }


def _model_constants(setup: RolloutSetup) -> dict:
    """Build model_constants(setup) (uncached)."""
    vehicle = setup.vehicle
    faults = setup.faults
    n = vehicle.thruster_count
    offsets = np.full(n, -1, dtype=np.int64)
    for position, j in enumerate(setup.driven):
        offsets[j] = position * setup.basis.size
    return {
        **vehicle_constants(vehicle, faults),
        'features': np.ascontiguousarray(setup.features()),
        'roles': np.array(setup.roles, dtype=np.int64),
        'param_offset': offsets,
        'lag': dynamics.rotor_lag_gain(setup.dt, vehicle.thruster_time_constant),
    }


class SetupCache:
    """
    What the kernels build from a setup, kept for the latest setups, by the setup's identity.

    A setup is immutable, so what is built from it (with an optional hashable extra key) can be
    shared by the calls that follow: callers must not write to it. Each entry holds its setup,
    so that an id is not reused while the entry lives. The lock: the node's worker and control
    threads both call the kernels. build(setup, extra) makes a missing entry.
    """

    def __init__(self, build: Callable[[RolloutSetup, Any], Any], size: int = 16) -> None:
        """Keep up to `size` entries built by `build`, the least recently used dropped."""
        self._build = build
        self._size = size
        self._entries: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get(self, setup: RolloutSetup, extra: Hashable = None) -> Any:
        """Return the entry of (setup, extra), built on first use."""
        key = (id(setup), extra)
        with self._lock:
            entry = self._entries.get(key)
            if entry is not None and entry[0] is setup:
                self._entries.move_to_end(key)
                return entry[1]
        value = self._build(setup, extra)
        with self._lock:
            self._entries[key] = (setup, value)
            self._entries.move_to_end(key)
            while len(self._entries) > self._size:
                self._entries.popitem(last=False)
        return value


# model_constants of the latest setups: a search calls the kernel with one setup for every
# generation (600 in the default budget), and building the constants again each time cost 1 ms
# of Python (0.6 s of bench_recovery's 4.7 s, profiled), a quarter of a call.
_model_constants_cache = SetupCache(lambda setup, _: _model_constants(setup))


def model_constants(setup: RolloutSetup) -> dict:
    """
    Return the kernel arguments that depend on the setup only, by the kernels' names.

    vehicle_constants(setup.vehicle, setup.faults), and: features (K, F), roles (n,) int64,
    param_offset (n,) int64 (-1 where not driven), lag (float, the rotor lag of setup.dt).
    Built once per setup (SetupCache): callers must not write to them.
    """
    return _model_constants_cache.get(setup)


def perturbation_rows(setup: RolloutSetup, perturbation: ModelPerturbation | None,
                      candidates: int) -> dict:
    """
    Return the per-run rows of the passes for S candidates, by the kernels' names.

    thrust_scale, added_mass_scale, damping_scale (S,) and current_ned (3, S): the setup's
    current plus each run's (rigid_body_pass takes its three rows). None: ones, the setup's
    current in every column.
    """
    if perturbation is None:
        # The nominal rows without ModelPerturbation's checks (a tenth of a search's calls'
        # Python time); read-only like its rows, so that the kernels see the same types.
        ones = np.ones(candidates)
        ones.setflags(write=False)
        thrust = added_mass = damping = ones
        run_current = np.zeros((candidates, 3))
    else:
        if perturbation.runs != candidates:
            raise ValueError(f'perturbation has {perturbation.runs} runs, thetas {candidates} '
                             'candidates (use ModelPerturbation.tile for common random '
                             'numbers)')
        thrust, added_mass, damping = (perturbation.thrust_scale,
                                       perturbation.added_mass_scale,
                                       perturbation.damping_scale)
        run_current = perturbation.current_ned
    current = np.asarray(setup.current, dtype=float) + run_current
    return {
        'thrust_scale': np.ascontiguousarray(thrust, dtype=float),
        'added_mass_scale': np.ascontiguousarray(added_mass, dtype=float),
        'damping_scale': np.ascontiguousarray(damping, dtype=float),
        'current_ned': np.ascontiguousarray(current.T),
    }


def run(setup: RolloutSetup, thetas: np.ndarray, noise: np.ndarray | None, record: bool,
        perturbation: ModelPerturbation | None = None) -> RolloutResult:
    """Run the kernel for S parameter vectors; see rollout.batched_rollout."""
    thetas = np.asarray(thetas, dtype=float)
    if thetas.ndim == 1:
        thetas = thetas[None, :]
    candidates = thetas.shape[0]
    if thetas.shape != (candidates, setup.parameter_count):
        raise ValueError(f'thetas must be (S, {setup.parameter_count}), got {thetas.shape}')
    n = setup.vehicle.thruster_count
    if noise is None:
        noise_rows = np.zeros((1, 1, 1))
    else:
        noise = np.asarray(noise, dtype=float)
        if noise.shape != (candidates, setup.steps, n):
            raise ValueError(f'noise must be ({candidates}, {setup.steps}, {n}), got '
                             f'{noise.shape}')
        noise_rows = np.ascontiguousarray(noise)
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
    c = model_constants(setup)
    rows = perturbation_rows(setup, perturbation, candidates)
    _rollout(np.array(setup.start), np.ascontiguousarray(thetas.T), c['features'], c['roles'],
             c['param_offset'], c['vertical_gain'], c['command_lo'], c['command_hi'],
             c['stuck'], c['stuck_value'], c['thrust_gain'], c['reverse_gain'], c['lag'],
             c['allocation_t'], c['m_rb'], c['added_mass'], c['lin'], c['quad'], c['net_weight'],
             c['moment_arm'], c['kp'], c['kd'], c['attitude_gain'], c['attitude'], setup.dt,
             np.array(setup.target), np.array(setup.target_velocity),
             setup.velocity_weight, setup.tolerance, noise_rows, noise is not None,
             rows['thrust_scale'], rows['added_mass_scale'], rows['damping_scale'],
             rows['current_ned'], record, states, commands, cost, time_to_target, final)
    return RolloutResult(cost=cost, time_to_target=time_to_target, final_state=final,
                         states=states if record else None,
                         commands=commands if record else None)
