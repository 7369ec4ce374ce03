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
One model step of S vehicle states, compiled: the fast twin of rollout.simulate_step.

The simulated flights' truth (closed_loop) and the current estimator (disturbance.py: the
prediction of every update and the five steps of its Jacobian) step the model once per
odometry sample or more. rollout.simulate_step, the readable reference, costs about 0.4 ms
a call in numpy (this step 0.05 ms, measured alone); those calls were half of a simulated
flight's time (cProfile of a re-allocation flight from rest, 60 s at 20 Hz: 5428 calls, 8.0
of 15.9 s under the profiler). The batched kernels' passes (_kernel_passes: thruster_pass,
rigid_body_pass) are the same physics over S states at once; this module runs them for one
step. Tests hold it to simulate_step to 1e-9.
"""

from auv_fault_recovery.core.model import dynamics, FaultState, VehicleConfig
from auv_fault_recovery.core.sim._kernel_passes import FASTMATH, PASSES_DIGEST, rigid_body_pass, \
    thruster_pass
from auv_fault_recovery.core.sim._open_loop_kernel import vehicle_constants
import numba
import numpy as np


def _build_step(passes_digest: int):
    # A closure over the passes' digest, so that numba's cache notices an edit of
    # _kernel_passes.py (see its docstring).

    @numba.njit(nogil=True, cache=True, error_model='numpy', fastmath=FASTMATH)
    def step_kernel(states, commands, dt, lag, command_lo, command_hi, stuck, stuck_value,
                    thrust_gain, reverse_gain, allocation_t, m_rb, added_mass, lin, quad,
                    net_weight, moment_arm, current_ned, out):
        """Advance states (S, size) under commands (S, n) and currents (S, 3) into out."""
        if passes_digest == 0:      # never true: puts the digest into the closure
            return
        n_states = states.shape[0]
        n_thrusters = commands.shape[1]
        rows = np.empty((13, n_states))
        for s in range(n_states):
            for i in range(13):
                rows[i, s] = states[s, i]
        current = np.empty((3, n_states))
        for s in range(n_states):
            for i in range(3):
                current[i, s] = current_ned[s, i]
        ones = np.ones(n_states)
        command = np.empty((n_thrusters, n_states))
        rotor = np.empty((n_thrusters, n_states))
        thrust = np.empty(n_states)
        tau = np.zeros((6, n_states))
        for j in range(n_thrusters):
            for s in range(n_states):
                command[j, s] = commands[s, j]
                rotor[j, s] = states[s, 13 + j]
            thruster_pass(command, j, command_lo[j], command_hi[j], stuck[j], stuck_value[j],
                          thrust_gain[j], reverse_gain[j], ones, lag, allocation_t, rotor,
                          thrust, tau)
            for s in range(n_states):
                out[s, 13 + j] = rotor[j, s]
        rigid_body_pass(dt, m_rb, added_mass, lin, quad, net_weight, moment_arm, ones, ones,
                        current[0], current[1], current[2], tau, rows[0], rows[1], rows[2],
                        rows[3], rows[4], rows[5], rows[6], rows[7], rows[8], rows[9],
                        rows[10], rows[11], rows[12])
        for s in range(n_states):
            for i in range(13):
                out[s, i] = rows[i, s]

    return step_kernel


_step = _build_step(PASSES_DIGEST)


class CompiledStep:
    """
    rollout.simulate_step of one vehicle and fault state, compiled, for one or S states.

    step(states, commands, dt, current_ned): states (size,) or (S, size); commands (n,) or
    (S, n), added noise included (saturation and faults are applied here); current_ned None,
    (3,) or (S, 3), m/s. Returns the new state(s), of the shape of `states`.
    """

    def __init__(self, vehicle: VehicleConfig, faults: FaultState) -> None:
        if not isinstance(vehicle, VehicleConfig):
            raise ValueError(f'vehicle: expected a VehicleConfig, got {type(vehicle).__name__}')
        if not isinstance(faults, FaultState) or faults.thruster_count != vehicle.thruster_count:
            raise ValueError(f'faults: expected a FaultState of {vehicle.thruster_count} '
                             'thrusters')
        self.vehicle = vehicle
        self.faults = faults
        self._constants = vehicle_constants(vehicle, faults)
        self._size = dynamics.state_size(vehicle.thruster_count)
        self._lags: dict = {}

    def step(self, states: np.ndarray, commands: np.ndarray, dt: float,
             current_ned: np.ndarray | None = None) -> np.ndarray:
        """Return the state(s) one step of dt later; see the class docstring."""
        # Writable C-contiguous copies, always: numba types a read-only array (a broadcast
        # view, a frozen plan's states) as another signature and compiles, or loads from its
        # cache, a second kernel on first use; 0.1 s inside an odometry callback, measured.
        single = np.ndim(states) == 1
        states = np.array(np.atleast_2d(states), dtype=float, order='C')
        count = states.shape[0]
        n = self.vehicle.thruster_count
        if states.ndim != 2 or states.shape[1] != self._size:
            raise ValueError(f'states: expected ({self._size},) or (S, {self._size}), got '
                             f'{states.shape}')
        commands = np.array(np.broadcast_to(np.asarray(commands, dtype=float), (count, n)),
                            order='C')
        current = np.zeros((count, 3)) if current_ned is None else \
            np.array(np.broadcast_to(np.asarray(current_ned, dtype=float), (count, 3)),
                     order='C')
        if not dt > 0.0:
            raise ValueError(f'dt must be > 0, got {dt!r}')
        lag = self._lags.get(dt)
        if lag is None:
            lag = self._lags[dt] = dynamics.rotor_lag_gain(dt, self.vehicle.thruster_time_constant)
        c = self._constants
        out = np.empty_like(states)
        _step(states, commands, float(dt), lag,
              c['command_lo'], c['command_hi'], c['stuck'], c['stuck_value'],
              c['thrust_gain'], c['reverse_gain'], c['allocation_t'], c['m_rb'],
              c['added_mass'], c['lin'], c['quad'], c['net_weight'], c['moment_arm'], current,
              out)
        return out[0] if single else out
