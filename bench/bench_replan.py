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
Benchmark of issue #7: replanning, warm starts, a partial fault and a second failure.

Core-level closed loop (no ROS, same core functions as recovery_node): the truth model has
model mismatch (damping and thrust scaled by 0.8) and a 0.05 m/s current across the path, and
Gaussian command noise; the planner knows none of it. Each scenario runs 30 noisy runs:
  - open loop (the paper): one plan at the start, flown to its end;
  - replanning: every `--period` s a new plan from the true state, with the remaining horizon
    (at least `--min-horizon` s), warm-started from the running plan shifted in time, started
    `--lead` s later from the state predicted under the running plan; no replan is started
    after the first plan's horizon, and the run ends with the last plan.
Warm start: evaluations until the best candidate's noiseless final error is <= 0.2 m, for a
replan 5 s into the default plan from the state the mismatched truth (with the current, without
noise) has reached by then, cold against warm-started with the running plan: the replan
continues the running plan's basis (basis_offset), so the running plan is in the first
population exactly, but it no longer reaches the target from the true state.
"""

import argparse
import dataclasses
import time

from auv_fault_recovery.core import dynamics
from auv_fault_recovery.core.faults import FaultState
from auv_fault_recovery.core.planner import plan_recovery, PlannerSettings
from auv_fault_recovery.core.receding_horizon import continued_setup, plan_commands, \
    predict_under_plan, remaining_horizon, shifted_warm_start
from auv_fault_recovery.core.rollout import batched_rollout, initial_state, RolloutSetup, \
    simulate_step
from auv_fault_recovery.core.search import SearchSettings
from auv_fault_recovery.core.vehicle import load_default_vehicle
import numpy as np

TARGET = (3.0, 0.0)


def truth_vehicle(vehicle, scale: float):
    """Return the vehicle with damping and thrust scaled (the model mismatch)."""
    thrusters = tuple(dataclasses.replace(t, max_thrust=t.max_thrust * scale)
                      for t in vehicle.thrusters)
    return dataclasses.replace(
        vehicle, quadratic_damping=tuple(d * scale for d in vehicle.quadratic_damping),
        linear_damping=tuple(d * scale for d in vehicle.linear_damping), thrusters=thrusters)


def fly(options, vehicle, truth, faults, replan: bool, seed: int, plan_cache: dict,
        second_failure: FaultState | None = None) -> float:
    """Fly one noisy run; return the final distance to the target."""
    rng = np.random.default_rng(seed)
    dt = 0.1
    state = initial_state(vehicle, position=(0.0, 0.0, 5.0))
    settings = PlannerSettings(search=SearchSettings(seed=0), threads=1)
    key = ('first', faults)
    if key not in plan_cache:
        plan_cache[key] = plan_recovery(
            RolloutSetup(vehicle, faults, tuple(state), TARGET), settings)
    plan = plan_cache[key]
    setup, theta, start = plan.setup, plan.theta, 0.0
    pending = None
    known_faults, true_faults = faults, faults
    first_end = setup.horizon
    t, end = 0.0, setup.horizon
    next_replan = options.period
    while t < end - 1e-9:
        if second_failure is not None and abs(t - 20.0) < dt / 2:
            true_faults = second_failure
        if second_failure is not None and abs(t - 20.0 - options.detect) < dt / 2:
            known_faults = second_failure          # detected: replan at once
            next_replan = t
        if replan and pending is None and t >= next_replan - 1e-9 and t < first_end:
            switch = t + options.lead
            predicted = predict_under_plan(setup, theta, state, t - start, options.lead)
            horizon = remaining_horizon(first_end, switch, dt, options.min_horizon)
            new_setup = continued_setup(setup, switch - start, faults=known_faults,
                                        start=tuple(predicted), horizon=horizon)
            warm = None
            if known_faults == setup.faults:
                warm = shifted_warm_start(setup, theta, switch - start, new_setup)[None]
            try:
                new_plan = plan_recovery(new_setup, dataclasses.replace(
                    settings, search=SearchSettings(seed=seed, max_generations=options.gens)),
                    initial=warm)
                pending = (new_plan, switch)
            except ValueError:
                theta = np.zeros_like(theta)    # infeasible: fail safe
            next_replan = t + options.period
        if pending is not None and t >= pending[1] - 1e-9:
            setup, theta, start = pending[0].setup, pending[0].theta, pending[1]
            end = max(end, start + setup.horizon)
            pending = None
        command = plan_commands(setup, theta, t - start, state, setup.start[2])
        command = command + rng.normal(0.0, options.noise, size=command.shape)
        state = simulate_step(truth, true_faults, state, command, dt,
                              current_ned=np.array([0.0, options.current, 0.0]))
        t += dt
    return float(np.linalg.norm(state[:2] - np.array(TARGET)))


def scenario(options, name, vehicle, truth, faults, second=None) -> dict:
    """Run the 30 noisy runs open loop and with replanning; print and return the figures."""
    cache: dict = {}
    results = {}
    for replan in (False, True):
        started = time.perf_counter()
        errors = np.array([fly(options, vehicle, truth, faults, replan, seed, cache, second)
                           for seed in range(options.runs)])
        label = 'on' if replan else 'off'
        results[label] = errors
        print(f'{name:<28} replanning {label:>3}: final error mean {errors.mean():.3f} m, '
              f'p95 {np.percentile(errors, 95):.3f} m, within 0.2 m '
              f'{np.mean(errors <= 0.2):.0%} ({time.perf_counter() - started:.0f} s)',
              flush=True)
    return results


def warm_start_ratio(options, vehicle) -> float:
    """Return evaluations to a usable plan, warm / cold, for a replan 5 s into the plan."""
    faults = FaultState.with_dead(5, [0])
    state = initial_state(vehicle, position=(0.0, 0.0, 5.0))
    first = plan_recovery(RolloutSetup(vehicle, faults, tuple(state), TARGET),
                          PlannerSettings(threads=1))
    truth = truth_vehicle(vehicle, options.mismatch)
    later = np.array(state)
    for k in range(50):                     # 5 s of the plan in the true water
        command = plan_commands(first.setup, first.theta, k * 0.1, later, state[2])
        later = simulate_step(truth, faults, later, command, 0.1,
                              current_ned=np.array([0.0, options.current, 0.0]))
    later[dynamics.STATE_ROTOR_OFFSET:] = 0.0   # as the node does: rotor speeds unmeasured
    setup = continued_setup(first.setup, 5.0, start=tuple(later), horizon=55.0)
    warm = shifted_warm_start(first.setup, first.theta, 5.0, setup)[None]
    as_is = batched_rollout(setup, warm).final_state[0, :2]
    print(f'warm start: the running plan from the true state at 5 s would end '
          f'{np.linalg.norm(as_is - np.array(TARGET)):.3f} m from the target')
    counts = {'cold': [], 'warm': []}
    for seed in range(options.warm_seeds):
        for label, initial in (('cold', None), ('warm', warm)):
            usable = []

            def progress(report, usable=usable) -> None:
                if usable or report.best_x is None:
                    return
                final = batched_rollout(setup, report.best_x[None]).final_state[0, :2]
                if np.linalg.norm(final - np.array(TARGET)) <= 0.2:
                    usable.append(report.evaluations)

            from auv_fault_recovery.core.search import differential_evolution
            from auv_fault_recovery.core.evaluation import rollout_costs
            result = differential_evolution(
                lambda x: rollout_costs(setup, x), setup.parameter_bounds(),
                SearchSettings(seed=seed, islands=5, max_generations=2000,
                               stall_generations=2000), initial=initial, progress=progress)
            counts[label].append(usable[0] if usable else result.evaluations)
    cold, warm_count = np.median(counts['cold']), np.median(counts['warm'])
    print(f'evaluations to the first usable plan (<= 0.2 m), median of {options.warm_seeds} '
          f'seeds: cold {cold:.0f}, warm {warm_count:.0f}')
    return warm_count / cold


def main() -> None:
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--runs', type=int, default=30)
    parser.add_argument('--period', type=float, default=5.0)
    parser.add_argument('--lead', type=float, default=1.0)
    parser.add_argument('--min-horizon', type=float, default=10.0)
    parser.add_argument('--gens', type=int, default=300)
    parser.add_argument('--noise', type=float, default=0.02)
    parser.add_argument('--current', type=float, default=0.05)
    parser.add_argument('--mismatch', type=float, default=0.8)
    parser.add_argument('--detect', type=float, default=0.5)
    parser.add_argument('--warm-seeds', type=int, default=5)
    options = parser.parse_args()
    vehicle = load_default_vehicle()
    truth = truth_vehicle(vehicle, options.mismatch)
    dead = FaultState.with_dead(5, [0])
    default = scenario(options, 'surge_port dead', vehicle, truth, dead)
    scenario(options, 'surge_port at 50 %', vehicle, truth,
             FaultState.healthy(5).with_fault(0, kind='partial', value=0.5))
    # A second horizontal thruster lost for good leaves one: unsteerable (planner.py), so the
    # second failure here is the remaining surge thruster dropping to half thrust.
    scenario(options, 'then starboard 50 % at 20 s', vehicle, truth, dead,
             second=dead.with_fault(1, kind='partial', value=0.5))
    ratio = warm_start_ratio(options, vehicle)
    off = np.percentile(default['off'], 95)
    on = np.percentile(default['on'], 95)
    print(f'p95 final error cut by replanning: {off / on:.1f}x (target >= 5x)')
    print(f'BENCH replan_final_error_p95_m_off {off:.3f}')
    print(f'BENCH replan_final_error_p95_m_on {on:.3f}')
    print(f'BENCH warmstart_evaluations_ratio {ratio:.3f}')


if __name__ == '__main__':
    main()
