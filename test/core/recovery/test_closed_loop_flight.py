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

"""Simulated flights through the executive (core/recovery/closed_loop.py)."""

from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
import math
import multiprocessing

from auv_fault_recovery.core.model import dynamics, FaultState, load_default_vehicle
from auv_fault_recovery.core.planning import plan_recovery
from auv_fault_recovery.core.recovery import closed_loop, CRUISE_S, ExecutiveSettings, \
    FlightScenario, fly_method, fly_trajectory, method_values, RecoveryExecutive
from auv_fault_recovery.core.sim import initial_state
import numpy as np
import pytest

SHORT = {'horizon_s': 20.0}
VEHICLE = load_default_vehicle()


def test_a_flight_depends_on_its_seed_only() -> None:
    scenario = FlightScenario('dead', 0, start='cruising', goal=(4.0, 0.0), duration_s=8.0)
    first, times, states = fly_trajectory(scenario, 'pinv', SHORT)
    again, _, states_again = fly_trajectory(scenario, 'pinv', SHORT)
    assert first == again
    np.testing.assert_array_equal(states, states_again)
    other, _, states_other = fly_trajectory(FlightScenario(
        'dead', 0, start='cruising', goal=(4.0, 0.0), duration_s=8.0, seed=1),
        'pinv', SHORT)
    assert not np.array_equal(states, states_other)


def _recovery_flight(scenario: FlightScenario) -> tuple:
    """Fly the recovery; return its outcome and final state (a task of another process)."""
    result, _, states = fly_trajectory(scenario, 'recovery', SHORT)
    return result.as_row(), states[-1]


def test_a_planned_flight_is_the_same_in_a_fresh_process() -> None:
    # What a campaign relies on (a local run and a cluster run give one table): the flight
    # with planning, replanning and the current estimate depends on its seed only, not on the
    # process (numba's cache, import order) it runs in. Spawned: a fresh interpreter, as a
    # Dask worker process is.
    scenario = FlightScenario('partial', 0, fault_value=0.5, goal=(1.5, 1.0),
                              damping_scale=0.8, current_ned=(0.0, 0.05, 0.0),
                              search_generations=30, duration_s=20.0)
    here, final_here = _recovery_flight(scenario)
    context = multiprocessing.get_context('spawn')
    with ProcessPoolExecutor(max_workers=1, mp_context=context) as pool:
        there, final_there = pool.submit(_recovery_flight, scenario).result(timeout=300)
    for timing in ('compute_s', 'cpu_s'):                # wall and CPU time, not the outcome
        del here[timing], there[timing]
    assert here == there
    # Bit for bit with warm numba caches; within rounding when one process compiles a kernel
    # and the other loads it from the cache that compile wrote (measured: 3 of 18 final state
    # components, roll-pitch quaternion and pitch rate, 5e-20 apart; the outcome the same).
    np.testing.assert_allclose(final_here, final_there, rtol=1e-12, atol=1e-15)
    assert here['strategy'] and not here['error']


def test_the_fault_breaks_the_nominal_controller_and_reallocation_mends_it() -> None:
    # The demo's scenario: moving at the goal when surge_port dies.
    scenario = FlightScenario('dead', 0, start='cruising', goal=(5.0, 0.0), duration_s=30.0)
    blind = fly_method(scenario, 'none')
    mended = fly_method(scenario, 'pinv')
    assert blind.final_error_m > 0.5 and not blind.reached
    assert mended.reached and mended.final_error_m < blind.final_error_m / 10


def test_the_paper_method_flies_its_first_plan_open_loop_as_predicted() -> None:
    # Without command noise, mismatch or detection delay the truth follows the plan's
    # prediction up to the integration step (0.05 s here, 0.1 s in the plan).
    scenario = FlightScenario('dead', 0, goal=(1.5, 0.0), command_noise_std=0.0,
                              detection_latency_s=0.0, search_generations=60)
    result = fly_method(scenario, 'paper', SHORT)
    assert result.replans == 0 and result.strategy.startswith('policy ') and not result.error
    assert math.isfinite(result.first_plan_error_m)
    assert result.final_error_m == pytest.approx(result.first_plan_error_m, abs=0.1)


def test_a_second_failure_reaches_the_recovery() -> None:
    scenario = FlightScenario('dead', 0, goal=(1.5, 0.0), search_generations=20,
                              second_fault=(4, 'dead', 0.0, 3.0))
    result = fly_method(scenario, 'recovery', SHORT)
    # Both surge_port and sway dead: one surge thruster left cannot steer to a point.
    assert result.error.startswith('infeasible')


def test_a_second_failure_is_judged_infeasible_on_the_whole_set() -> None:
    # surge_port alone leaves the plane steerable; with sway the set does not, and the
    # flight says so (feasible is the whole set's) while the recovery flies its fallback.
    scenario = FlightScenario('dead', 0, goal=(1.5, 0.0), search_generations=20,
                              second_fault=(4, 'dead', 0.0, 3.0), duration_s=5.0)
    result = fly_method(scenario, 'recovery', SHORT)
    assert not result.feasible
    assert 'lost directions' in result.error and 'fallback (surface)' in result.error


def test_two_faults_in_the_same_step_are_told_together() -> None:
    # delay 0: one event, both faults from the first instant; the recovery is told both at
    # its latency and plans for both (surge_port at half thrust, sway dead: still steerable).
    scenario = FlightScenario('partial', 0, fault_value=0.5, goal=(1.5, 0.0),
                              more_faults=((4, 'dead', 0.0, 0.0),), search_generations=20,
                              duration_s=5.0)
    [(delay, both)] = scenario.fault_events(5)
    assert delay == 0.0 and both.kind(0) == 'partial' and both.kind(4) == 'dead'
    assert scenario.fault_count == 2
    result = fly_method(scenario, 'recovery', SHORT)
    assert result.feasible and not result.error
    assert result.first_isolation.startswith('surge_port partial') and 'sway dead' in \
        result.first_isolation
    assert result.detection_s == pytest.approx(0.25)


def test_later_faults_add_up_in_time_order() -> None:
    scenario = FlightScenario('dead', 0, more_faults=((4, 'partial', 0.5, 9.0),
                                                      (1, 'inverted', 0.0, 2.0)))
    events = scenario.fault_events(5)
    assert [delay for delay, _ in events] == [0.0, 2.0, 9.0]
    assert [f.kind(1) for _, f in events] == ['healthy', 'inverted', 'inverted']
    assert [f.kind(4) for _, f in events] == ['healthy', 'healthy', 'partial']
    assert scenario.true_faults(5, second=True) == events[-1][1]


def _flown_after_isolation_s(method: str, duration_s: float) -> float:
    values = method_values(method)
    return values['deadline_s'] + values['start_margin_s'] + duration_s


def test_the_latency_model_tells_the_true_fault_at_its_latency() -> None:
    scenario = FlightScenario('stuck', 4, fault_value=0.3, start='cruising', goal=(0.0, 3.0),
                              detection_latency_s=0.4, duration_s=5.0)
    result, times, states = fly_trajectory(scenario, 'pinv')
    assert result.detection_s == pytest.approx(0.4)
    # The attitude and depth figures are the trajectory's, from the fault on: the Girona 500
    # stays level by its metacentric height and holds its depth.
    after = states[times >= CRUISE_S - 1e-9]
    euler = np.degrees(np.abs(dynamics.quaternion_to_euler(after[:, 3:7])[:, :2]))
    assert result.max_tilt_deg == pytest.approx(euler.max()) and result.max_tilt_deg < 10.0
    assert result.max_depth_error_m == pytest.approx(np.abs(after[:, 2] - 5.0).max())
    assert result.max_depth_error_m < 0.3
    assert result.first_isolation == 'sway stuck at 0.30'
    assert result.first_isolation_kind == 'stuck'
    assert times[-1] == pytest.approx(CRUISE_S + 0.4 + _flown_after_isolation_s('pinv', 5.0))


def test_the_monitor_isolates_a_dead_thruster_within_the_fdi_target() -> None:
    # From rest, the goal 3 m ahead: both surge thrusters are driven hard at once, so the
    # detector sees surge_port's residual within bench_fdi's target (0.5 s), and names it.
    scenario = FlightScenario('dead', 0, start='rest', goal=(3.0, 0.0), detection='monitor',
                              duration_s=10.0)
    result = fly_method(scenario, 'pinv')
    assert 0.0 < result.detection_s <= 0.5
    assert result.first_isolation == 'surge_port dead' and result.first_isolation_kind == 'dead'
    latency = fly_method(replace(scenario, detection='latency'), 'pinv')
    assert latency.detection_s == pytest.approx(0.25)


def test_the_monitor_does_not_see_a_stuck_rotor_asked_for_what_it_gives() -> None:
    # Cruising toward a goal abeam, the nominal controller asks the sway thruster for about
    # 0.3, what it is stuck at: command and thrust agree, so the fault is told seconds late,
    # and the flight still runs its full length after it.
    scenario = FlightScenario('stuck', 4, fault_value=0.3, start='cruising', goal=(0.0, 3.0),
                              detection='monitor', duration_s=10.0)
    result, times, _ = fly_trajectory(scenario, 'pinv')
    assert result.detection_s > 2.0
    assert result.first_isolation.startswith('sway ')
    assert times[-1] == pytest.approx(CRUISE_S + result.detection_s +
                                      _flown_after_isolation_s('pinv', 10.0), abs=0.06)


@pytest.mark.parametrize('changes', [{'fault_type': 'broken'}, {'start': 'flying'},
                                     {'goal': (1.0,)}, {'damping_scale': 0.0},
                                     {'command_noise_std': -1.0}, {'second_fault': (4, 'dead')},
                                     {'detection': 'oracle'},
                                     {'more_faults': ((4, 'dead', 0.0, -1.0),)},
                                     {'more_faults': ((4, 'melted', 0.0, 0.0),)}])
def test_bad_scenarios_are_rejected(changes) -> None:
    with pytest.raises(ValueError):
        FlightScenario(**{'fault_type': 'dead', 'fault_thruster': 0, **changes})


def test_an_unknown_method_is_rejected() -> None:
    with pytest.raises(ValueError, match='method'):
        fly_method(FlightScenario('dead', 0), 'hope')


def _trajectory(positions, velocity=(0.0, 0.0, 0.0), yaw: float = 0.0, dt: float = 0.5):
    """Return (times, states) at the given (x, y) positions, the last state moving at velocity."""
    states = [initial_state(VEHICLE, position=(x, y, 5.0), euler=(0.0, 0.0, yaw))
              for x, y in positions]
    states[-1] = initial_state(VEHICLE, position=(*positions[-1], 5.0), euler=(0.0, 0.0, yaw),
                               velocity=(*velocity, 0.0, 0.0, 0.0))
    return np.arange(len(states)) * dt, np.array(states)


def test_held_needs_the_last_seconds_near_the_goal_and_a_stop_where_it_can_hold() -> None:
    goal = (3.0, 0.0)
    # 20 s on the goal, 0.05 m off, stopped: held.
    times, states = _trajectory([(3.05, 0.0)] * 41)
    worst, speed, held = closed_loop.hold_figures(times, states, goal, can_hold=True)
    assert worst == pytest.approx(0.05) and speed == pytest.approx(0.0) and held
    # Passing through the goal at T at 0.3 m/s (body surge, heading east: the speed is over
    # ground): at the goal at T, 0.6 m off 2 s before; reached but not held.
    path = [(3.0, -1.0 + 0.15 * k) for k in range(11)][-7:]
    times, states = _trajectory([(3.0, -2.0)] * 30 + path[:-1] + [(3.0, 0.0)],
                                velocity=(0.3, 0.0, 0.0), yaw=np.pi / 2)
    worst, speed, held = closed_loop.hold_figures(times, states, goal, can_hold=True)
    assert speed == pytest.approx(0.3) and worst > 0.2 and not held
    # A fault set that cannot hold is scored by the arrival.
    assert closed_loop.hold_figures(times, states, goal, can_hold=False)[2]
    # Near throughout, but still moving at T: not held; the window is the last 5 s only.
    times, states = _trajectory([(0.0, 0.0)] * 10 + [(3.1, 0.0)] * 11, velocity=(0.1, 0, 0))
    worst, speed, held = closed_loop.hold_figures(times, states, goal, can_hold=True)
    assert worst == pytest.approx(0.1) and not held
    assert closed_loop.hold_figures(times, states, goal, can_hold=True, speed_mps=0.2)[2]
    # Away at T: neither criterion.
    times, states = _trajectory([(3.0, 0.0)] * 20 + [(3.3, 0.0)])
    assert not closed_loop.hold_figures(times, states, goal, can_hold=False)[2]
    with pytest.raises(ValueError, match='one row per time'):
        closed_loop.hold_figures(times[:-1], states, goal, can_hold=True)


def test_a_fault_set_that_cannot_hold_is_the_stuck_sway_thruster() -> None:
    healthy = FaultState.healthy(VEHICLE.thruster_count)
    assert closed_loop.holds_position(VEHICLE, healthy.with_fault(0, kind='dead', value=None))
    assert closed_loop.holds_position(VEHICLE, healthy.with_fault(0, kind='stuck', value=0.3))
    assert not closed_loop.holds_position(VEHICLE, healthy.with_fault(4, kind='stuck',
                                                                      value=0.3))


def test_a_flight_records_both_criteria_on_its_true_fault_set() -> None:
    stuck = FlightScenario('stuck', 4, fault_value=0.3, goal=(0.0, 2.0), duration_s=10.0)
    result = fly_method(stuck, 'pinv')
    assert not result.holds_position and result.held == result.reached
    assert math.isfinite(result.hold_max_error_m) and math.isfinite(result.end_speed_mps)
    dead = fly_method(FlightScenario('dead', 0, goal=(1.0, 0.0), duration_s=40.0), 'pinv')
    assert dead.holds_position
    assert dead.held == (dead.reached and dead.hold_max_error_m <= closed_loop.NEAR_M and
                         dead.end_speed_mps <= closed_loop.HOLD_SPEED_MPS)
    row = dead.as_row()
    assert {'held', 'holds_position', 'hold_max_error_m', 'end_speed_mps', 'cpu_s',
            'budget'} <= set(row)
    assert row['budget'] == 'no planning'


def test_paper_is_the_papers_pipeline_whatever_the_parameters_say() -> None:
    extensions = {'refine': True, 'feedback_seed': True, 'warm_start': True,
                  'replan_period_s': 5.0, 'replan_deviation_m': 0.1, 'replan_end_error_m': 0.1}
    paper = ExecutiveSettings.from_values(method_values('paper', extensions))
    assert not paper.planner.refine and not paper.planner.feedback_seed
    assert not paper.warm_start
    assert (paper.replan_period_s, paper.replan_deviation_m, paper.replan_end_error_m) == \
        (0.0, 0.0, 0.0)
    assert (paper.planner.top_n, paper.planner.noise_runs) == (5, 30)
    # The package's variant keeps its extensions (the flights' method turns off replans only).
    refined = ExecutiveSettings.from_values(method_values('paper_refined'))
    assert refined.planner.refine and refined.planner.feedback_seed and refined.warm_start
    assert refined.strategy == 'paper_refined'


def test_the_executive_plans_paper_by_de_alone_and_flies_the_covariance_pick() -> None:
    calls = []

    def recording(setup, planner_settings, **kwargs):
        calls.append((planner_settings, kwargs))
        return plan_recovery(setup, planner_settings, **kwargs)
    small = {'horizon_s': 10.0, 'max_generations': 5, 'noise_runs': 4, 'n_top': 2}
    for strategy in ('paper', 'paper_refined'):
        executive = RecoveryExecutive(VEHICLE, ExecutiveSettings.from_values(
            method_values(strategy, small)), planner=recording, library_size=0)
        executive.on_goal(0.0, np.array([2.0, 0.0, 5.0]))
        executive.on_odometry(0.0, initial_state(VEHICLE, position=(0.0, 0.0, 5.0)))
        executive.on_faults(0.0, FaultState.with_dead(VEHICLE.thruster_count, [0]))
        [request] = executive.take_requests()
        plan = request.run()
        # What flies is the table's selection, open loop.
        assert plan.strategy == 'open_loop' and plan.strategy_label.startswith('policy ')
        np.testing.assert_array_equal(plan.theta,
                                      plan.candidate_thetas[plan.table.selected])
    (paper, paper_kwargs), (refined, _) = calls
    assert (paper.refine, paper.feedback_seed, paper_kwargs['initial']) == (False, False, None)
    assert (refined.refine, refined.feedback_seed) == (True, True)


def test_the_flight_cpu_covers_every_plan_request_and_not_the_truth(monkeypatch) -> None:
    # A fake process clock: each plan request costs 100 s of it, each truth step 1000 s, and
    # nothing else moves it. The flight's cpu_s is then 100 s per request exactly.
    clock, requests = [0.0], [0]
    monkeypatch.setattr(closed_loop.time, 'process_time', lambda: clock[0])
    real_request, real_step = closed_loop.run_request, closed_loop.CompiledStep

    def request(*args):
        clock[0] += 100.0
        requests[0] += 1
        return real_request(*args)

    class Step(real_step):
        def step(self, *args):
            clock[0] += 1000.0
            return super().step(*args)
    monkeypatch.setattr(closed_loop, 'run_request', request)
    monkeypatch.setattr(closed_loop, 'CompiledStep', Step)
    scenario = FlightScenario('dead', 0, goal=(1.5, 0.0), search_generations=5)
    result = fly_method(scenario, 'paper', SHORT)
    assert requests[0] == 1 and result.cpu_s == pytest.approx(100.0)    # one plan, no replan
    assert result.budget == 'DE 5 generations/plan, no wall deadline'
    requests[0] = 0
    recovery = fly_method(scenario, 'recovery', {**SHORT, 'replan_period_s': 5.0})
    assert recovery.replans >= 1 and requests[0] >= 1 + recovery.replans
    assert recovery.cpu_s == pytest.approx(100.0 * requests[0])
    assert recovery.budget.endswith(', LM to its iteration budget')


def test_the_flight_cpu_is_the_processes_and_positive() -> None:
    scenario = FlightScenario('dead', 0, goal=(1.5, 0.0), search_generations=5)
    result = fly_method(scenario, 'paper', SHORT)
    assert result.cpu_s > 0.0 and math.isfinite(result.cpu_s)
