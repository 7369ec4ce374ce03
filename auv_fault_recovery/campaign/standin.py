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
A cheap deterministic stand-in for the flight function, for the campaign's own tests.

Same API as core/recovery/closed_loop.py (FlightScenario, FlightResult, METHODS, fly_method), no
vehicle model: a 2-D point mass steered to the goal by a PD law whose authority depends on the
method and the fault, with command noise from a generator seeded by the scenario's seed and
the method's name (zlib.crc32, the same in every process, unlike hash()). It is not a model
of anything; it gives the runner work of a controllable size and results that differ by
scenario. Overrides it reads (never recovery-node parameters):
  standin_steps (int, default 600): integration steps, i.e. the task's cost;
  standin_fail_method (str): this method raises RuntimeError (an erroring scenario);
  standin_infeasible_thruster (int): faults on this thruster are infeasible.
"""

from dataclasses import asdict, dataclass
import math
import time
import zlib

from auv_fault_recovery.core.model import FaultState, load_default_vehicle
from auv_fault_recovery.core.planning import PlanRecord
from auv_fault_recovery.core.sim import initial_state, RolloutSetup
import numpy as np

METHODS = ('none', 'reallocation', 'top1', 'paper', 'recovery')
HOLD_WINDOW_S, HOLD_SPEED_MPS, NEAR_M = 5.0, 0.05, 0.2       # closed_loop.py's
# Share of the control authority each method recovers (made up: the stand-in's only knob).
_AUTHORITY = {'none': 0.2, 'reallocation': 0.6, 'top1': 0.7, 'paper': 0.8, 'recovery': 1.0}
_FAULT_LOSS = {'dead': 0.5, 'partial': 0.25, 'stuck': 0.6, 'inverted': 0.4}


@dataclass(frozen=True)
class FlightScenario:
    """The scenario fields of core/recovery/closed_loop.py's FlightScenario."""

    fault_type: str
    fault_thruster: int
    fault_value: float = 0.0
    start: str = 'rest'
    goal: tuple = (3.0, 0.0)
    damping_scale: float = 1.0
    thrust_scale: float = 1.0
    current_ned: tuple = (0.0, 0.0, 0.0)
    command_noise_std: float = 0.02
    detection_latency_s: float = 0.25
    duration_s: float = 60.0
    seed: int = 0
    more_faults: tuple = ()     # further faults (thruster, kind, value, delay_s); not flown here


@dataclass(frozen=True)
class FlightResult:
    """The result fields of core/recovery/closed_loop.py's FlightResult."""

    method: str
    final_error_m: float
    time_to_near_s: float
    reached: bool
    feasible: bool
    replans: int
    strategy: str
    compute_s: float
    error: str = ''
    plans: tuple = ()          # PlanRecords or (RolloutSetup, theta, predicted error m)
    # The stricter criterion's fields (closed_loop.py): a stuck sway thruster cannot hold.
    holds_position: bool = True
    hold_max_error_m: float = math.nan
    end_speed_mps: float = math.nan
    held: bool = False
    cpu_s: float = math.nan
    budget: str = 'stand-in'

    def as_row(self) -> dict:
        """Return the result as a table row (without the plans)."""
        row = asdict(self)
        row.pop('plans')
        return row


def fly_method(scenario: FlightScenario, method: str, overrides: dict | None = None,
               record_plans: bool = False) -> FlightResult:
    """Fly the stand-in; deterministic in (scenario, method, overrides)."""
    started, cpu_started = time.perf_counter(), time.process_time()
    overrides = overrides or {}
    if method not in METHODS:
        raise ValueError(f'unknown method {method!r}')
    if overrides.get('standin_fail_method') == method:
        raise RuntimeError(f'stand-in failure of {method} (standin_fail_method)')
    if overrides.get('standin_infeasible_thruster') == scenario.fault_thruster:
        return FlightResult(method, math.nan, math.nan, False, False, 0, 'none',
                            time.perf_counter() - started)
    rng = np.random.default_rng([scenario.seed, zlib.crc32(method.encode()),
                                 scenario.fault_thruster])
    steps = int(overrides.get('standin_steps', 600))
    dt = scenario.duration_s / steps
    gain = _AUTHORITY[method] * (1.0 - _FAULT_LOSS[scenario.fault_type]
                                 * (1.0 - _AUTHORITY[method])) * scenario.thrust_scale
    goal = np.array(scenario.goal, dtype=float)
    position = np.zeros(2)
    velocity = np.array([0.5, 0.0]) if scenario.start == 'cruising' else np.zeros(2)
    drift = np.array(scenario.current_ned[:2]) * (1.0 - _AUTHORITY[method])
    near_time = math.nan
    window_worst = 0.0
    for k in range(steps):
        command = gain * (0.05 * (goal - position) - 0.4 * velocity)
        command += rng.normal(0.0, scenario.command_noise_std, 2) * 0.05
        velocity += dt * (command - 0.05 * scenario.damping_scale * velocity)
        position += dt * (velocity + drift)
        if math.isnan(near_time) and np.linalg.norm(goal - position) <= 0.2:
            near_time = (k + 1) * dt
        if (k + 1) * dt >= scenario.duration_s - HOLD_WINDOW_S - 1e-9:
            window_worst = max(window_worst, float(np.linalg.norm(goal - position)))
    error = float(np.linalg.norm(goal - position))
    can_hold = not (scenario.fault_type == 'stuck' and scenario.fault_thruster == 4)
    speed = float(np.linalg.norm(velocity))
    held = error <= NEAR_M and (not can_hold or (window_worst <= NEAR_M and
                                                 speed <= HOLD_SPEED_MPS))
    plans = ()
    theta = rng.normal(0.0, 0.1, 16)
    if record_plans and method == 'recovery':
        # The (RolloutSetup, theta, predicted error) form core/recovery/closed_loop.py can return.
        vehicle = load_default_vehicle()
        setup = RolloutSetup(vehicle, FaultState.with_dead(5, [0]), tuple(initial_state(
            vehicle, position=(0.0, 0.0, 5.0))), tuple(goal), horizon=scenario.duration_s)
        plans = ((setup, theta, error),)
    elif record_plans and method == 'paper':
        plans = (PlanRecord(efficiency=(0.0, 1.0, 1.0, 1.0, 1.0),
                            stuck_command=(None,) * 5, inverted=(False,) * 5, driven=(1, 4),
                            relative_goal=tuple(goal),
                            start_velocity=(float(velocity[0]), 0.0, 0.0),
                            horizon_s=scenario.duration_s, dt_s=0.1, basis_order=3,
                            basis_horizon_s=scenario.duration_s, basis_offset_s=0.0,
                            theta=tuple(theta), predicted_final_error_m=error),)
    return FlightResult(method, error, near_time, error <= 0.2, True, 0, method,
                        time.perf_counter() - started, plans=plans, holds_position=can_hold,
                        hold_max_error_m=window_worst, end_speed_mps=speed, held=held,
                        cpu_s=time.process_time() - cpu_started)
