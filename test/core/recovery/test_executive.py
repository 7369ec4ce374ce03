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
The recovery lifecycle, event by event, without ROS, threads or sleeps.

Time is injected: every event carries its node-clock time, and plan requests are run in line
(the real planner, on a short horizon and a small budget, so each plan takes milliseconds).
"""

import dataclasses
import math

from auv_fault_recovery.core.control import feedback_reference_rollout
from auv_fault_recovery.core.model import dynamics, FaultState, load_default_vehicle
from auv_fault_recovery.core.planning import plan_commands, plan_recovery, SearchProgress
from auv_fault_recovery.core.recovery import choose_strategy, ExecutiveSettings, LogEvent, \
    LogLevel, PlanAdopted, predict_flight, predict_hold, RecoveryExecutive, run_request, \
    same_failed_thrusters, StatusChanged, with_overrides
from auv_fault_recovery.core.sim import hold_commands, initial_state, reference_rollout, \
    simulate_step
import numpy as np
import pytest

VEHICLE = load_default_vehicle()
N = VEHICLE.thruster_count
GOAL = np.array([2.0, 0.0, 5.0])
DEAD = FaultState.with_dead(N, [0])
# The lifecycle tests fly the covariance-selected policy open loop (its commands are the
# plan's own) with the package's pipeline and replanning: paper_refined (`paper` is the paper's
# own pipeline, which never replans).
SMALL = {'horizon_s': 10.0, 'max_generations': 20, 'noise_runs': 4, 'n_top': 2,
         'replan_deviation_m': 0.0, 'replan_end_error_m': 0.0, 'min_replan_horizon_s': 2.0,
         'strategy': 'paper_refined'}


SMALL_DEADLINE = ExecutiveSettings.from_values(SMALL).deadline_s
SMALL_MARGIN = ExecutiveSettings.from_values(SMALL).start_margin_s


def settings(**overrides) -> ExecutiveSettings:
    return ExecutiveSettings.from_values({**SMALL, **overrides})


def rest_state() -> np.ndarray:
    return initial_state(VEHICLE, position=(0.0, 0.0, 5.0))


def coasting_state() -> np.ndarray:
    return initial_state(VEHICLE, position=(0.0, 0.0, 5.0), velocity=(0.4, 0, 0, 0, 0, 0))


def started(*, planner=plan_recovery, faults: FaultState = DEAD, state: np.ndarray | None = None,
            odometry_s: float = 0.0, fault_s: float = 0.0, **overrides) -> RecoveryExecutive:
    """
    Return an executive told the goal at t = 0, then the odometry and the faults.

    Defaults: at rest at (0, 0, 5) m, surge_port dead, both at t = 0; overrides are settings.
    """
    executive = RecoveryExecutive(VEHICLE, settings(**overrides), planner=planner)
    executive.on_goal(0.0, GOAL)
    executive.on_odometry(odometry_s, rest_state() if state is None else state)
    executive.on_faults(fault_s, faults)
    return executive


def complete(executive: RecoveryExecutive, now: float) -> list:
    """Run every pending request in line and deliver it at `now`; return the requests."""
    requests = executive.take_requests()
    for request in requests:
        plan, failure = run_request(executive, request, now)
        executive.on_plan_result(now, request, plan, failure)
    return requests


def logs(executive: RecoveryExecutive) -> list:
    return [event.text for event in executive.take_events() if isinstance(event, LogEvent)]


def test_idle_until_a_fault_then_waiting_for_what_is_missing() -> None:
    executive = RecoveryExecutive(VEHICLE, settings())
    assert executive.tick(0.0) is None and executive.mode == 'idle'
    executive.on_faults(0.0, DEAD)
    assert executive.mode == 'waiting' and 'odometry' in executive.reason
    assert not executive.take_requests()
    executive.on_odometry(0.1, rest_state())
    assert executive.mode == 'waiting' and 'goal' in executive.reason
    np.testing.assert_array_equal(executive.tick(0.1), np.zeros(N))
    executive.on_goal(0.2, GOAL)
    assert executive.mode == 'planning'
    requests = executive.take_requests()
    assert [(r.kind, r.reason) for r in requests] == [('plan', 'new fault set')]
    assert requests[0].start_s == pytest.approx(0.2 + executive.lead_s())


def test_idle_says_whether_a_fault_would_plan_at_once() -> None:
    executive = RecoveryExecutive(VEHICLE, settings())
    assert 'no odometry or goal yet' in executive.status(0.0)['reason']
    executive.on_goal(0.1, GOAL)
    assert executive.mode == 'idle' and executive.reason.endswith('no odometry yet')
    assert StatusChanged() in executive.take_events()
    executive.on_odometry(0.2, rest_state())
    assert executive.mode == 'idle' and 'ready' in executive.reason
    assert StatusChanged() in executive.take_events()
    executive.on_odometry(0.3, rest_state())
    assert StatusChanged() not in executive.take_events()     # later odometry changes nothing
    executive.on_faults(0.4, DEAD)
    assert executive.mode == 'planning' and executive.mode_since_s == 0.4
    executive.on_faults(0.5, FaultState.healthy(N))
    assert executive.mode == 'idle' and 'ready' in executive.reason


def test_hold_then_the_plan_on_its_step_grid_then_done() -> None:
    executive = started()
    hold = executive.tick(0.5)
    horizontal = list(VEHICLE.indices_in_group('horizontal'))
    np.testing.assert_array_equal(hold[horizontal], 0.0)
    [request] = complete(executive, 0.5)
    assert executive.mode == 'executing'
    assert any(isinstance(event, PlanAdopted) for event in executive.take_events())
    plan, start = executive.active.plan, request.start_s
    # Before the start the hold goes on; then step k's command over [t_k, t_k + dt).
    np.testing.assert_array_equal(executive.tick(start - 0.01)[horizontal], 0.0)
    for t in (0.0, 0.05, 0.1, 3.33, 9.95):
        command = executive.tick(start + t)
        k = int(math.floor(t / plan.setup.dt + 1e-9))
        np.testing.assert_allclose(command[list(plan.setup.driven)],
                                   plan.driven_commands(k * plan.setup.dt))
        assert command[0] == 0.0           # the dead thruster is never commanded
    np.testing.assert_array_equal(executive.tick(start + plan.setup.horizon), np.zeros(N))
    assert executive.mode == 'done' and executive.mode_since_s == start + plan.setup.horizon
    assert executive.reason == \
        f'plan finished; distance to goal {executive.distance_to_goal():.3f} m'


def test_a_plan_for_a_cancelled_job_is_dropped_and_the_new_one_flies() -> None:
    executive = started()
    [old] = executive.take_requests()
    second = DEAD.with_fault(4, kind='partial', value=0.5)
    executive.on_faults(0.3, second)
    assert old.cancel.is_set()
    [new] = executive.take_requests()
    plan, failure = run_request(executive, old, 0.4)
    executive.on_plan_result(0.4, old, plan, failure)
    assert executive.mode == 'planning' and executive.active is None
    plan, failure = run_request(executive, new, 0.5)
    executive.on_plan_result(0.5, new, plan, failure)
    assert executive.mode == 'executing'
    assert executive.active.plan.setup.faults == second


def test_a_late_plan_starts_at_once_and_says_so() -> None:
    executive = started()
    [request] = executive.take_requests()
    late = request.start_s + 0.7
    plan, failure = run_request(executive, request, late)
    executive.on_plan_result(late, request, plan, failure)
    assert any('0.70 s late' in line for line in logs(executive))
    command = executive.tick(late)
    k = int(math.floor(0.7 / plan.setup.dt + 1e-9))
    np.testing.assert_allclose(command[list(plan.setup.driven)],
                               plan.driven_commands(k * plan.setup.dt))


def test_all_healthy_cancels_everything_and_stops_commanding() -> None:
    executive = started()
    [request] = executive.take_requests()
    executive.on_faults(0.2, FaultState.healthy(N))
    assert request.cancel.is_set() and executive.mode == 'idle'
    assert executive.tick(0.3) is None


UNSTEERABLE = FaultState.with_dead(N, [0, 4])     # surge_starboard alone is left


@pytest.mark.parametrize('action', ['stop', 'hold_depth', 'surface'])
def test_an_unsteerable_fault_set_fails_at_once_and_flies_the_fallback(action) -> None:
    # Nothing to plan: failed at the fault, no request, the lost directions named, and the
    # fallback flown: zero thrust, the depth held, or a reference rising at surface_rate_mps.
    executive = started(faults=UNSTEERABLE, infeasible_action=action, surface_rate_mps=0.2)
    assert executive.take_requests() == []
    assert executive.mode == 'failed' and executive.reason.startswith('infeasible')
    assert "['surge_starboard']" in executive.reason
    assert 'lost directions surge, sway, yaw' in executive.reason
    assert f'fallback ({action})' in executive.reason
    state = rest_state()            # at 5 m, as when it gave up
    command = executive.tick(10.0)
    if action == 'stop':
        np.testing.assert_array_equal(command, np.zeros(N))
        return
    target = 5.0 if action == 'hold_depth' else 5.0 - 0.2 * 10.0
    np.testing.assert_allclose(command, hold_commands(VEHICLE, UNSTEERABLE, state, target))
    if action == 'surface':
        assert 'surfacing at 0.2 m/s' in executive.reason
        # 30 s later the reference has reached the surface and stays there.
        np.testing.assert_allclose(executive.tick(40.0),
                                   hold_commands(VEHICLE, UNSTEERABLE, state, 0.0))


def test_a_fallback_without_vertical_thrusters_says_it_cannot() -> None:
    faults = FaultState.with_dead(N, [0, 2, 3, 4])
    executive = started(faults=faults, infeasible_action='surface')
    assert 'no vertical thruster is left' in executive.reason
    np.testing.assert_array_equal(executive.tick(1.0), np.zeros(N))


def test_an_infeasible_plan_result_flies_the_fallback_too() -> None:
    # The planner's own check (a fault set the executive's check let through, here a planner
    # that says so): the same fallback.
    from auv_fault_recovery.core.planning import RecoveryInfeasible

    def infeasible(*args, **kwargs):
        raise RecoveryInfeasible('lost directions sway')
    executive = started(planner=infeasible, infeasible_action='hold_depth')
    complete(executive, 0.1)
    assert executive.mode == 'failed'
    assert executive.reason.startswith('infeasible: lost directions sway; fallback (hold_depth)')
    np.testing.assert_allclose(executive.tick(0.2),
                               hold_commands(VEHICLE, DEAD, rest_state(), 5.0))


def test_a_bad_infeasible_action_is_refused() -> None:
    with pytest.raises(ValueError, match='infeasible_action must be one of'):
        ExecutiveSettings.from_values(with_overrides({'infeasible_action': 'sink'}))


def test_a_planner_exception_fails_the_recovery_and_the_executive_lives_on() -> None:
    def broken(*args, **kwargs):
        raise RuntimeError('solver exploded')

    executive = started(planner=broken)
    complete(executive, 0.1)
    assert executive.mode == 'failed'
    assert executive.reason == 'planning error: RuntimeError: solver exploded'
    executive.on_faults(0.5, FaultState.healthy(N))
    assert executive.mode == 'idle'


def test_periodic_replan_hands_over_bumplessly_on_the_step_grid() -> None:
    executive = started(replan_period_s=2.0)
    [first] = complete(executive, 0.1)
    start = first.start_s
    old = executive.active.plan
    now = start + 2.03
    executive.on_odometry(now, rest_state())
    executive.tick(now)
    [replan] = executive.take_requests()
    assert replan.kind == 'replan' and replan.reason == 'period'
    assert executive.status(now)['last_replan_reason'] == 'period'
    steps = (replan.start_s - start) / old.setup.dt
    assert steps == pytest.approx(round(steps)) and replan.start_s >= now + executive.lead_s()
    plan, failure = run_request(executive, replan, now)
    executive.on_plan_result(now, replan, plan, failure)
    # The running plan flies up to the switch; the new one from its first step on.
    before = executive.tick(replan.start_s - 0.01)
    k = int(math.floor((replan.start_s - 0.01 - start) / old.setup.dt + 1e-9))
    np.testing.assert_allclose(before[list(old.setup.driven)], old.driven_commands(k * 0.1))
    after = executive.tick(replan.start_s)
    np.testing.assert_allclose(after[list(plan.setup.driven)], plan.driven_commands(0.0))
    assert executive.active.plan is plan and executive.status(replan.start_s)['replans'] == 1
    # The replan continues the running plan's basis and starts from its predicted state.
    assert plan.setup.basis_offset == pytest.approx(replan.start_s - start)


def test_a_replan_starts_where_the_running_plan_takes_the_vehicle_for_the_time_left() -> None:
    recording = RecordingPlanner()
    executive = started(planner=recording, replan_period_s=2.0)
    [first] = complete(executive, 0.1)
    old, start = executive.active.plan, first.start_s
    dt = old.setup.dt
    # Odometry 1.5 s into the plan, off its prediction, rotor entries non-zero (unmeasured).
    stamp = start + 1.5
    measured = np.array(old.predicted_states[15])
    measured[:2] += (0.3, -0.2)
    measured[dynamics.STATE_ROTOR_OFFSET:] = 0.7
    executive.on_odometry(stamp, measured)
    now = start + 2.03
    executive.tick(now)
    [replan] = executive.take_requests()
    replan.run()
    setup, _, kwargs = recording.calls[-1]
    # The start: the running plan's commands flown from the odometry (rotors at rest, as
    # unknown) from its stamp to the switch, at the fault's depth.
    state = np.array(measured)
    state[dynamics.STATE_ROTOR_OFFSET:] = 0.0
    driven = list(old.setup.driven)
    for k in range(int(round((replan.start_s - stamp) / dt))):
        command = hold_commands(VEHICLE, DEAD, state, old.setup.start[2])
        command[driven] = old.driven_commands(stamp - start + k * dt)
        state = simulate_step(VEHICLE, DEAD, state, command, dt)
    state[2] = old.setup.start[2]
    np.testing.assert_allclose(setup.start, state, atol=1e-9)
    # The time left of the mission, and the running policy continued as the warm start.
    assert setup.horizon == pytest.approx(start + SMALL['horizon_s'] - replan.start_s)
    [warm] = kwargs['initial']
    continued = dataclasses.replace(old, setup=setup, theta=warm)
    for t in (0.0, 1.3, setup.horizon - dt):
        np.testing.assert_allclose(continued.driven_commands(t),
                                   old.driven_commands(t + replan.start_s - start), atol=1e-12)


def test_the_current_is_learnt_from_the_odometry_and_the_commands_and_replanned_in() -> None:
    # The vehicle flies the executive's commands in a 0.1 m/s current it is not told: fed the
    # odometry, the executive estimates the current (against the commands it gave), says so in
    # its status, and the next replan's model assumes it.
    recording = RecordingPlanner()
    executive = started(planner=recording, replan_period_s=6.0)
    [first] = complete(executive, 0.1)
    assert executive.current_estimate().tolist() == [0.0, 0.0, 0.0]
    water = np.array([0.0, 0.1, 0.0])
    state, dt, now = rest_state(), executive.settings.dt, 0.0
    requests = []
    while not requests:
        assert now < first.start_s + 7.0, 'no periodic replan'
        estimate = executive.current_estimate()         # as the tick that replans sees it
        state = simulate_step(VEHICLE, DEAD, state, executive.tick(now), dt, current_ned=water)
        requests = executive.take_requests()
        now += dt
        executive.on_odometry(now, state)
    assert np.linalg.norm(estimate - water) < 0.02, estimate
    np.testing.assert_allclose(executive.status(now)['current_estimate_ned'],
                               executive.current_estimate())
    [replan] = requests
    replan.run()
    np.testing.assert_allclose(recording.calls[-1][0].current, estimate, atol=1e-12)


def test_the_vehicle_off_the_predicted_path_triggers_a_replan() -> None:
    executive = started(replan_deviation_m=0.1)
    [first] = complete(executive, 0.1)
    now = first.start_s + 1.0
    predicted = executive.active.predicted_position(now)
    state = rest_state()
    state[:2] = predicted + np.array([0.0, 0.05])
    executive.on_odometry(now, state)
    executive.tick(now)
    assert not executive.take_requests()          # 5 cm: within the 0.1 m threshold
    state[:2] = predicted + np.array([0.0, 0.15])
    executive.on_odometry(now + 0.05, state)
    executive.tick(now + 0.05)
    [replan] = executive.take_requests()
    assert replan.reason == 'deviation 0.15 m'


def test_a_plan_predicted_to_miss_is_refined_once_while_it_gains() -> None:
    executive = started(replan_end_error_m=1e-6, max_generations=2)
    [first] = complete(executive, 0.1)
    assert executive.active.plan.predicted_final_error > 1e-6
    now = first.start_s + 0.5
    executive.tick(now)
    [replan] = executive.take_requests()
    assert replan.reason.startswith('plan ends')
    # The same plan is not refined twice.
    plan, failure = None, 'planning error: test'
    executive.on_plan_result(now, replan, plan, failure)
    executive.tick(replan.start_s + 0.1)
    assert not executive.take_requests()


class EndErrorPlanner:
    """plan_recovery, its plans' predicted end moved to the next of `errors` (m east)."""

    def __init__(self, errors) -> None:
        self.errors = list(errors)

    def __call__(self, setup, planner_settings, **kwargs):
        plan = plan_recovery(setup, planner_settings, **kwargs)
        states = np.array(plan.predicted_states)
        states[-1, :2] = np.array(setup.target) + (self.errors.pop(0), 0.0)
        return dataclasses.replace(plan, predicted_states=states)


@pytest.mark.parametrize('second_error, refined_again', [(0.95, False), (0.85, True)])
def test_a_missing_plan_is_refined_again_only_if_the_last_refinement_gained_10_percent(
        second_error: float, refined_again: bool) -> None:
    executive = started(planner=EndErrorPlanner([1.0, second_error, 0.5]),
                        replan_end_error_m=0.2)
    [first] = complete(executive, 0.1)
    assert executive.active.plan.predicted_final_error == pytest.approx(1.0)
    now = first.start_s + 0.5
    executive.tick(now)
    [refinement] = complete(executive, now)
    assert refinement.reason == 'plan ends 1.00 m from the goal'
    executive.tick(refinement.start_s)
    assert executive.active.plan.predicted_final_error == pytest.approx(second_error)
    executive.tick(refinement.start_s + 0.1)
    again = executive.take_requests()
    assert [r.reason for r in again] == \
        ([f'plan ends {second_error:.2f} m from the goal'] if refined_again else [])


def test_a_failed_replan_keeps_the_running_plan_and_backs_off() -> None:
    executive = started(replan_period_s=1.0)
    [first] = complete(executive, 0.1)
    running = executive.active.plan
    now = first.start_s + 1.0
    executive.tick(now)
    [replan] = executive.take_requests()
    executive.on_plan_result(now + 0.5, replan, None, 'planning error: test')
    assert executive.active.plan is running and executive.mode == 'executing'
    assert executive.status(now)['last_replan_reason'] == 'replan failed: planning error: test'
    executive.tick(replan.start_s - 0.05)
    assert not executive.take_requests()          # no retry before one lead time
    executive.tick(replan.start_s + 0.05)
    assert [r.kind for r in executive.take_requests()] == ['replan']


def flown_by_loop(plan, state: np.ndarray, plan_time: float, duration: float,
                  faults: FaultState) -> np.ndarray:
    """Return the state after `duration` s of the open-loop plan's commands on `faults`."""
    setup = plan.setup
    state = np.array(state)
    for k in range(int(round(duration / setup.dt))):
        command = plan_commands(setup, plan.theta, plan_time + k * setup.dt, state,
                                setup.start[2])
        state = simulate_step(VEHICLE, faults, state, command, setup.dt)
    return state


def test_a_refined_estimate_does_not_restart_the_recovery() -> None:
    partial = FaultState.healthy(N).with_fault(0, kind='partial', value=0.5)
    executive = RecoveryExecutive(VEHICLE, settings(replan_deviation_m=0.1))
    executive.on_goal(0.0, GOAL)
    executive.on_odometry(0.0, rest_state())
    executive.on_faults(0.0, partial)
    [first] = complete(executive, 0.1)
    now = first.start_s + 1.0
    # The vehicle on its predicted path: no deviation replan.
    on_path = executive.active.plan.predicted_states[10].copy()
    on_path[dynamics.STATE_ROTOR_OFFSET:] = 0.0
    measured = on_path.copy()
    measured[dynamics.STATE_ROTOR_OFFSET:] = 0.6        # odometry does not know the rotors
    executive.on_odometry(now, measured)
    executive.tick(now)
    # A small refinement: no new hold, no new job, and no replan if the end barely moves.
    executive.on_faults(now, partial.with_fault(0, kind='partial', value=0.49))
    assert executive.mode == 'executing' and not executive.take_requests()
    executive.tick(now + 0.05)
    assert not executive.take_requests()
    assert any('no replan' in line for line in logs(executive))
    # Partial becoming stuck: the same thruster, so a warm replan, not a fresh plan.
    stuck = FaultState.healthy(N).with_fault(0, kind='stuck', value=0.3)
    executive.on_faults(now + 0.1, stuck)
    assert executive.mode == 'executing'
    executive.tick(now + 0.15)
    [update] = executive.take_requests()
    assert update.kind == 'update'
    moved = float(update.reason.removeprefix('fault estimate moves the end by ').split()[0])
    # How far: the running plan flown from the odometry to its end, on the model it was
    # planned on and on the stuck one (a plain loop over its commands).
    running = executive.active.plan
    left = first.start_s + running.setup.horizon - now
    ends = [flown_by_loop(running, on_path, now - first.start_s, left, faults)[:2]
            for faults in (partial, stuck)]
    assert moved > 0.1
    assert moved == pytest.approx(np.linalg.norm(ends[1] - ends[0]), abs=0.005)
    plan, failure = run_request(executive, update, now + 0.2)
    executive.on_plan_result(now + 0.2, update, plan, failure)
    executive.tick(update.start_s)
    assert executive.active.plan.setup.faults == stuck and executive.mode == 'executing'
    assert 0 not in executive.active.plan.setup.driven
    # The update starts where the running plan takes the vehicle with the thruster STUCK: its
    # commands (thruster 0's included, which a stuck rotor ignores) stepped on the stuck model.
    state = flown_by_loop(running, on_path, now - first.start_s, update.start_s - now, stuck)
    start = np.array(executive.active.plan.setup.start)
    np.testing.assert_allclose(start[:2], state[:2], rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(start[7:], state[7:], rtol=0.0, atol=1e-9)


@pytest.mark.parametrize('strategy', ['reallocation', 'paper'])
def test_odometry_stamped_just_before_the_plan_took_over_is_predicted_from_its_start(
        strategy: str) -> None:
    # The node's odometry comes at 50 Hz, its control ticks at 20 Hz: at the first tick of a
    # plan the latest odometry can be stamped a few ms before the plan's start. A refined
    # estimate checked then, and a replan asked then, predicted the plan from a negative plan
    # time, which the feedback laws reject: the recovery node died in the demo (stuck 0.3).
    partial = FaultState.healthy(N).with_fault(0, kind='partial', value=0.5)
    executive = started(faults=partial, strategy=strategy, replan_deviation_m=1e-6)
    [first] = complete(executive, 0.1)
    executive.on_odometry(first.start_s - 0.016, executive.active.plan.setup.start)
    stuck = FaultState.healthy(N).with_fault(0, kind='stuck', value=0.3)
    executive.on_faults(first.start_s - 0.01, stuck)
    executive.tick(first.start_s)
    [update] = executive.take_requests()
    assert update.kind == 'update'
    plan, failure = run_request(executive, update, first.start_s + 0.1)
    assert failure == '' and plan is not None
    # From the plan's start: as the same odometry stamped at the start.
    running = executive.active.plan
    setup = running.setup
    late = predict_flight(running, setup, np.array(setup.start), -0.016, 1.0)
    np.testing.assert_array_equal(late, predict_flight(running, setup, np.array(setup.start),
                                                       0.0, 1.0))


def test_a_failing_replan_check_leaves_the_running_plan_flying(monkeypatch) -> None:
    partial = FaultState.healthy(N).with_fault(0, kind='partial', value=0.5)
    executive = started(faults=partial, strategy='reallocation', replan_deviation_m=0.1)
    [first] = complete(executive, 0.1)
    now = first.start_s + 0.5
    state = np.array(executive.active.plan.setup.start)
    executive.on_odometry(now, state)
    expected = executive.tick(now)
    logs(executive)

    def broken(*args) -> float:
        raise RuntimeError('cannot predict')
    monkeypatch.setattr(executive, '_fault_update_effect', broken)
    executive.on_faults(now, partial.with_fault(0, kind='partial', value=0.45))
    np.testing.assert_array_equal(executive.tick(now), expected)
    executive.tick(now + 0.05)
    assert executive.mode == 'executing' and not executive.take_requests()
    errors = [event.text for event in executive.take_events()
              if isinstance(event, LogEvent) and event.level == LogLevel.ERROR]
    assert errors == ['replan check failed, the running plan goes on: RuntimeError: '
                      'cannot predict']


def test_a_new_thruster_failing_starts_a_fresh_plan_with_a_hold() -> None:
    executive = started(replan_period_s=1.0)
    [first] = complete(executive, 0.1)
    now = first.start_s + 1.0
    executive.tick(now)
    [replan] = executive.take_requests()
    second = DEAD.with_fault(4, kind='partial', value=0.5)
    executive.on_faults(now + 0.1, second)      # during the replan
    assert replan.cancel.is_set() and executive.mode == 'planning'
    plan, failure = run_request(executive, replan, now + 0.2)
    executive.on_plan_result(now + 0.2, replan, plan, failure)
    assert executive.active is None              # the replan for the old set is dropped
    [fresh] = executive.take_requests()
    assert fresh.kind == 'plan'
    horizontal = list(VEHICLE.indices_in_group('horizontal'))
    np.testing.assert_array_equal(executive.tick(now + 0.3)[horizontal], 0.0)


def test_new_settings_take_effect_on_the_next_plan_only() -> None:
    seen = []

    def recording(setup, planner_settings, **kwargs):
        seen.append(planner_settings.alpha)
        return plan_recovery(setup, planner_settings, **kwargs)

    executive = started(planner=recording)
    [request] = executive.take_requests()
    executive.on_settings(settings(alpha=0.25))
    executive.on_plan_result(0.1, request, *run_request(executive, request, 0.1))
    executive.on_faults(0.2, DEAD.with_fault(4, kind='partial', value=0.5))
    complete(executive, 0.3)
    assert seen == [0.5, 0.25]


def test_the_first_plan_starts_from_the_state_predicted_under_the_hold() -> None:
    executive = started(state=coasting_state())
    [request] = complete(executive, 0.1)
    start = np.array(executive.active.plan.setup.start)
    # It coasts forward over the lead (1 s): about 0.3 m at a decaying 0.4 m/s.
    assert 0.2 < start[0] < 0.4 and start[2] == 5.0
    assert start[dynamics.STATE_LINEAR_VELOCITY][0] < 0.4


def test_same_failed_thrusters() -> None:
    partial = FaultState.healthy(N).with_fault(0, kind='partial', value=0.5)
    assert same_failed_thrusters(partial, DEAD)
    assert same_failed_thrusters(partial, partial.with_fault(0, kind='stuck', value=0.2))
    assert not same_failed_thrusters(partial, DEAD.with_fault(4, kind='dead'))
    assert not same_failed_thrusters(FaultState.healthy(N), DEAD)


def test_the_reallocation_strategy_flies_the_same_law_after_a_token_search() -> None:
    executive = started(strategy='reallocation', max_generations=200)
    [request] = executive.take_requests()
    plan, failure = run_request(executive, request, 0.1)
    assert not failure and plan.generations == 1 and not request.searched
    # What flies depends on the law and the noisy runs only: the same as after a full search.
    full = plan_recovery(plan.setup, settings(max_generations=200).planner)
    searched = choose_strategy(full, settings(strategy='reallocation'))
    assert searched.generations > 1 and plan.strategy == searched.strategy == 'reallocation'
    np.testing.assert_array_equal(plan.predicted_states, searched.predicted_states)
    executive.on_plan_result(0.1, request, plan, failure)
    assert executive.active.plan is plan
    assert len(executive.library.lookup(plan.setup)) == 0    # no token policy to warm-start
    paper = started(strategy='paper')
    [request] = complete(paper, 0.1)
    assert request.searched and len(paper.library.lookup(paper.active.plan.setup)) == 1


def test_a_feedback_strategy_is_flown_from_the_odometry() -> None:
    executive = started(strategy='reallocation', replan_period_s=2.0)
    [first] = complete(executive, 0.1)
    plan = executive.active.plan
    assert plan.strategy == 'reallocation' and plan.strategy_label == 'reallocation'
    law = plan.feedback.controller(VEHICLE, DEAD)
    state = initial_state(VEHICLE, position=(0.4, 0.1, 5.1), euler=(0.0, 0.0, 0.2),
                          velocity=(0.2, 0.0, 0.0, 0.0, 0.0, 0.05))
    now = first.start_s + 0.5
    executive.on_odometry(now, state)
    np.testing.assert_allclose(executive.tick(now), law.command(0.5, state))
    # A replan of a feedback strategy starts from the state its law is predicted to reach,
    # and the new law takes over at the switch.
    now = first.start_s + 2.0
    executive.on_odometry(now, state)
    executive.tick(now)
    [replan] = executive.take_requests()
    new, failure = run_request(executive, replan, now)
    executive.on_plan_result(now, replan, new, failure)
    executive.on_odometry(replan.start_s, state)
    np.testing.assert_allclose(executive.tick(replan.start_s),
                               new.feedback.controller(VEHICLE, DEAD).command(0.0, state))
    assert executive.active.plan is new


def test_a_new_goal_is_taken_up_by_a_replan_and_after_done_by_a_new_plan() -> None:
    executive = started()
    [first] = complete(executive, 0.1)
    now = first.start_s + 1.0
    executive.tick(now)
    assert not executive.take_requests()
    executive.on_goal(now, np.array([1.0, 1.0, 5.0]))
    executive.tick(now + 0.05)
    [replan] = executive.take_requests()
    assert replan.kind == 'replan' and replan.reason == 'new goal'
    executive.on_plan_result(now + 0.1, replan, *run_request(executive, replan, now + 0.1))
    executive.tick(replan.start_s)
    assert executive.active.plan.setup.target == (1.0, 1.0)
    executive.tick(executive.active.end_s + 1.0)
    assert executive.mode == 'done'
    executive.on_goal(executive.active.end_s + 1.5, GOAL)
    assert executive.mode == 'planning'
    assert [r.kind for r in executive.take_requests()] == ['plan']


def test_the_status_says_whether_the_vehicle_can_stop_on_the_goal() -> None:
    executive = RecoveryExecutive(VEHICLE, settings())
    assert executive.status(0.0)['holds_position'] is True
    # surge_port dead: the sway thruster and the other surge thruster still stop it anywhere.
    executive.on_faults(0.0, DEAD)
    assert executive.status(0.0)['holds_position'] is True
    assert not any('cannot stop' in line for line in logs(executive))
    # The sway thruster stuck at 0.3: 8.1 N across the only direction left (body x): it
    # cannot stop, once, with a warning; the sway thruster dead instead: it can (it turns).
    executive.on_faults(0.1, FaultState.healthy(N).with_fault(4, kind='stuck', value=0.3))
    assert executive.status(0.1)['holds_position'] is False
    assert sum('cannot stop on the goal' in line for line in logs(executive)) == 1
    executive.on_faults(0.2, FaultState.healthy(N).with_fault(4, kind='stuck', value=0.35))
    assert not any('cannot stop' in line for line in logs(executive))
    executive.on_faults(0.3, FaultState.with_dead(N, [4]))
    assert executive.status(0.3)['holds_position'] is True


def events(executive: RecoveryExecutive) -> list:
    return executive.take_events()


@pytest.mark.parametrize('kind_of_change', ['period', 'update'])
def test_a_replan_or_an_update_found_infeasible_fails_the_recovery(kind_of_change) -> None:
    partial = FaultState.healthy(N).with_fault(0, kind='partial', value=0.5)
    executive = started(replan_period_s=1.0 if kind_of_change == 'period' else 0.0,
                        replan_deviation_m=0.1)
    executive.on_faults(0.0, partial)
    [first] = complete(executive, 0.1)
    now = first.start_s + 1.0
    if kind_of_change == 'update':
        executive.on_faults(now, FaultState.healthy(N).with_fault(0, kind='stuck', value=0.3))
    executive.tick(now)
    [replan] = executive.take_requests()
    assert replan.kind == ('replan' if kind_of_change == 'period' else 'update')
    events(executive)
    executive.on_plan_result(now + 0.5, replan, None, 'infeasible: nothing steers')
    assert executive.mode == 'failed'
    assert executive.reason.startswith('infeasible: nothing steers; fallback (surface)')
    assert executive.mode_since_s == now + 0.5
    seen = events(executive)
    assert LogEvent(LogLevel.ERROR, f'status failed: {executive.reason}') in seen
    assert StatusChanged() in seen
    assert executive.tick(now + 0.6) is not None and not executive.take_requests()


def test_a_failed_replan_warns_and_republishes_the_status() -> None:
    executive = started(replan_period_s=1.0)
    [first] = complete(executive, 0.1)
    now = first.start_s + 1.0
    executive.tick(now)
    [replan] = executive.take_requests()
    events(executive)
    executive.on_plan_result(now + 0.5, replan, None, 'planning error: test')
    seen = events(executive)
    assert LogEvent(LogLevel.WARN, 'replan failed, the running plan goes on: planning error: '
                    'test') in seen
    assert StatusChanged() in seen and executive.mode == 'executing'


def test_a_result_of_a_cancelled_request_is_dropped() -> None:
    executive = started(replan_period_s=1.0)
    [first] = complete(executive, 0.1)
    running = executive.active
    now = first.start_s + 1.0
    executive.tick(now)
    [replan] = executive.take_requests()
    replan.cancel.set()          # the same job, but called off (a newer fault set, shutdown)
    plan, failure = run_request(executive, replan, now + 0.2)
    executive.on_plan_result(now + 0.2, replan, plan, failure)
    executive.tick(replan.start_s + 0.1)
    assert executive.active is running


def test_the_first_plan_flies_as_a_plan_and_a_replan_as_a_replan() -> None:
    executive = started(replan_period_s=1.0)
    [first] = complete(executive, 0.1)
    assert executive.active.kind == 'plan' and executive.active.realtime is False
    seen = events(executive)
    assert [e for e in seen if isinstance(e, PlanAdopted)] == [PlanAdopted(executive.active)]
    assert executive.mode == 'executing' and executive.mode_since_s == 0.1
    assert executive.reason == f'plan starts at t = {first.start_s:.2f} s'
    ready = [e for e in seen if isinstance(e, LogEvent) and e.text.startswith('plan ready')]
    assert ready and ready[0].level == LogLevel.INFO
    now = first.start_s + 1.0
    executive.tick(now)
    [replan] = executive.take_requests()
    executive.on_plan_result(now + 0.2, replan, *run_request(executive, replan, now + 0.2))
    executive.tick(replan.start_s)
    assert executive.active.kind == 'replan' and executive.active.realtime is False
    assert executive.status(replan.start_s)['replans'] == 1


def test_the_status_carries_the_state_the_plan_and_the_estimates() -> None:
    executive = started()
    [first] = complete(executive, 0.1)
    now = first.start_s + 0.5
    here = rest_state()
    here[:2] = (0.5, -0.2)
    executive.on_odometry(now, here)
    status = executive.status(now)
    plan = executive.active.plan
    assert status['state'] == 'executing' and status['since_s'] == 0.1
    assert status['reason'] == f'plan starts at t = {first.start_s:.2f} s'
    assert status['faults'] == ['dead'] + ['healthy'] * (N - 1)
    assert status['plan_start_s'] == first.start_s and status['replans'] == 0
    assert status['replanning'] is False and status['time_s'] == now
    assert status['distance_to_goal_m'] == pytest.approx(math.hypot(2.0 - 0.5, 0.2))
    assert status['current_estimate_ned'] == [0.0, 0.0, 0.0]
    assert len(status['current_std_ned']) == 3 and status['current_std_ned'][0] > 0.0
    assert status['selected_rank'] == plan.selected_rank
    assert status['plan_time_s'] == pytest.approx(now - first.start_s)
    assert status['strategy'] == plan.strategy == 'open_loop'
    assert status['strategy_label'] == plan.strategy_label


def test_a_goal_moved_while_flying_replans_to_it() -> None:
    executive = started()
    [first] = complete(executive, 0.1)
    now = first.start_s + 0.5
    executive.on_goal(now, GOAL + np.array([0.0, 0.5, 0.0]))
    executive.tick(now)
    [replan] = executive.take_requests()
    assert replan.reason == 'new goal'
    plan, failure = run_request(executive, replan, now)
    assert plan.setup.target == (2.0, 0.5)


def test_the_period_counts_from_the_first_plan_then_from_the_last_replan() -> None:
    executive = started(replan_period_s=2.0)
    [first] = complete(executive, 0.1)
    executive.tick(first.start_s + 1.9)
    assert not executive.take_requests()
    executive.tick(first.start_s + 2.0)
    [replan] = executive.take_requests()
    assert replan.reason == 'period'
    asked = first.start_s + 2.0
    executive.on_plan_result(asked + 0.1, replan, *run_request(executive, replan, asked))
    executive.tick(replan.start_s)
    executive.tick(asked + 1.9)
    assert not executive.take_requests()
    executive.tick(asked + 2.0)
    [second] = executive.take_requests()
    assert second.reason == 'period'
    executive.on_plan_result(asked + 2.1, second, *run_request(executive, second, asked + 2.0))
    executive.tick(second.start_s)
    assert executive.status(second.start_s)['replans'] == 2
    assert sum(isinstance(event, PlanAdopted) for event in events(executive)) == 3   # 2 replans


def test_every_parameter_reaches_its_setting() -> None:
    # Values unlike the defaults, so that a parameter dropped on the way (left at the
    # setting's default) or swapped with another shows.
    values = {'alpha': 0.3, 'n_top': 4, 'noise_runs': 7, 'noise_std': 0.07, 'near_m': 0.3,
              'horizon_s': 20.0, 'dt_s': 0.2, 'velocity_weight': 40.0, 'tolerance_m': 0.03,
              'fourier_order': 2, 'population_factor': 1.5, 'mutation_min': 0.6,
              'mutation_max': 0.7, 'crossover': 0.5, 'max_generations': 77, 'deadline_s': 0.6,
              'refine': False, 'feedback_seed': False, 'start_margin_s': 0.3,
              'min_separation_m': 0.15, 'covariance_metric': 'trace', 'seed': 11,
              'threads': 2, 'replan_period_s': 3.0, 'replan_deviation_m': 0.2,
              'replan_end_error_m': 0.25, 'min_replan_horizon_s': 5.0, 'warm_start': False,
              'strategy': 'tracking', 'portfolio_mpc': True, 'uncertainty_damping_std': 0.11,
              'uncertainty_thrust_std': 0.12, 'uncertainty_added_mass_std': 0.13,
              'uncertainty_current_std': 0.04}
    s = ExecutiveSettings.from_values(values)
    search = s.planner.search
    assert (search.population_factor, search.islands, search.mutation, search.crossover,
            search.max_generations, search.deadline_s, search.seed) == \
        (1.5, 4, (0.6, 0.7), 0.5, 77, 0.6, 11)
    p = s.planner
    assert (p.top_n, p.min_separation_m, p.noise_runs, p.noise_std, p.noise_seed, p.alpha,
            p.covariance_metric, p.near_m, p.threads, p.refine, p.feedback_seed) == \
        (4, 0.15, 7, 0.07, 11, 0.3, 'trace', 0.3, 2, False, False)
    assert dict(s.setup_args) == {'horizon': 20.0, 'dt': 0.2, 'velocity_weight': 40.0,
                                  'tolerance': 0.03, 'basis_order': 2}
    assert (s.deadline_s, s.start_margin_s, s.replan_period_s, s.replan_deviation_m,
            s.replan_end_error_m, s.min_replan_horizon_s, s.warm_start, s.strategy,
            s.portfolio_mpc) == (0.6, 0.3, 3.0, 0.2, 0.25, 5.0, False, 'tracking', True)
    u = s.uncertainty
    assert (u.damping_std, u.thrust_std, u.added_mass_std, u.current_std) == \
        (0.11, 0.12, 0.13, 0.04)


def test_paper_flies_the_selected_policy_and_top1_the_noiselessly_best() -> None:
    plan = plan_recovery(started().take_requests()[0].run().setup,
                         settings(n_top=3, refine=False).planner)
    assert len(plan.candidate_thetas) >= 2
    # The selection made the second candidate (rank 2), as the covariance analysis can.
    second = dataclasses.replace(plan, theta=plan.candidate_thetas[1].copy(),
                                 table=dataclasses.replace(plan.table, selected=1))
    assert second.selected_rank == 2
    paper = choose_strategy(second, settings(strategy='paper'))
    np.testing.assert_array_equal(paper.theta, plan.candidate_thetas[1])
    assert paper.strategy_label == 'policy 2' and paper.strategy == 'open_loop'
    top1 = choose_strategy(second, settings(strategy='top1'))
    np.testing.assert_array_equal(top1.theta, plan.candidate_thetas[0])
    assert top1.strategy_label == 'policy 1' and top1.selected_rank == 1
    flown = reference_rollout(plan.setup, plan.candidate_thetas[0])
    np.testing.assert_allclose(top1.predicted_states, flown.states, atol=1e-9)
    np.testing.assert_allclose(top1.setpoints, flown.commands, atol=1e-9)


def test_a_feedback_plan_is_predicted_in_the_current_from_its_plan_time() -> None:
    # A tracking plan, flown from the start by the scalar reference in a 0.1 m/s current: from
    # the state it reaches 2 s in, predict_flight must land 3 s later where the reference is at
    # 5 s. The same prediction in still water, or from plan time 0, lands elsewhere.
    plan = choose_strategy(started().take_requests()[0].run(), settings(strategy='tracking'))
    assert plan.strategy == 'tracking'
    water = dataclasses.replace(plan.setup, current=(0.0, 0.1, 0.0))
    flight = feedback_reference_rollout(water, plan.feedback.controller(VEHICLE, DEAD))
    dt = water.dt
    k0, k1 = int(round(2.0 / dt)), int(round(5.0 / dt))
    predicted = predict_flight(plan, water, flight.states[k0], k0 * dt, (k1 - k0) * dt)
    np.testing.assert_allclose(predicted, flight.states[k1], atol=1e-9)
    still = predict_flight(plan, plan.setup, flight.states[k0], k0 * dt, (k1 - k0) * dt)
    early = predict_flight(plan, water, flight.states[k0], 0.0, (k1 - k0) * dt)
    for other in (still, early):
        assert np.linalg.norm(other[:2] - flight.states[k1, :2]) > 0.01


class RecordingPlanner:
    """plan_recovery, keeping what each call was given."""

    def __init__(self) -> None:
        self.calls = []

    def __call__(self, setup, planner_settings, **kwargs):
        self.calls.append((setup, planner_settings, kwargs))
        return plan_recovery(setup, planner_settings, **kwargs)


def test_the_planner_gets_the_requests_cancel_progress_and_warm_start() -> None:
    recording = RecordingPlanner()
    executive = started(planner=recording)
    [request] = executive.take_requests()
    reports = []
    executive.on_plan_result(0.1, request, request.run(reports.append))
    setup, planner_settings, kwargs = recording.calls[0]
    assert kwargs['cancel'] is request.cancel and kwargs['initial'] is None
    assert reports and reports[-1].generation == planner_settings.search.max_generations
    assert planner_settings.refine is True and planner_settings.feedback_seed is True
    assert setup.horizon == SMALL['horizon_s']              # the settings' setup arguments
    first_theta = executive.active.plan.theta
    # The same fault set again later, from a new start: a fresh plan, warm from the library.
    executive.on_faults(1.0, FaultState.with_dead(N, [4]))
    executive.take_requests()
    executive.on_faults(2.0, DEAD)
    [again] = executive.take_requests()
    again.run()
    np.testing.assert_array_equal(recording.calls[-1][2]['initial'], [first_theta])


def test_a_token_search_neither_refines_nor_seeds() -> None:
    recording = RecordingPlanner()
    executive = started(planner=recording, strategy='reallocation')
    executive.take_requests()[0].run()
    planner_settings = recording.calls[0][1]
    assert planner_settings.refine is False and planner_settings.feedback_seed is False
    assert planner_settings.search.max_generations == 1


def test_the_hold_predicted_from_a_late_odometry_stamp() -> None:
    # Odometry 0.4 s old when the fault comes: the hold is predicted from its stamp.
    moving = coasting_state()
    executive = started(state=moving, odometry_s=0.2, fault_s=0.6)
    [request] = executive.take_requests()
    setup = request.run().setup
    expected = predict_hold(VEHICLE, DEAD, moving, request.start_s - 0.2, setup.dt)
    np.testing.assert_allclose(setup.start[:2], expected[:2], atol=1e-12)
    # Meanwhile the vertical thrusters hold the depth measured at the fault (5 m).
    command = executive.tick(0.7)
    hold = hold_commands(VEHICLE, DEAD, moving, 5.0)
    vertical = list(VEHICLE.indices_in_group('vertical'))
    np.testing.assert_allclose(command[vertical], hold[vertical])


def test_the_search_progress_of_the_current_job_shows_while_planning() -> None:
    executive = started()
    [request] = executive.take_requests()
    report = SearchProgress(generation=7, best_cost=12.5, evaluations=560, elapsed_s=0.3)
    executive.on_progress(request.job - 1, report)           # an older job's: ignored
    assert 'generation' not in executive.status(0.05)
    executive.on_progress(request.job, report)
    status = executive.status(0.05)
    assert (status['generation'], status['best_cost'], status['evaluations'],
            status['elapsed_s']) == (7, 12.5, 560, 0.3)
    executive.on_plan_result(0.1, request, *run_request(executive, request, 0.1))
    assert 'generation' not in executive.status(0.1)          # executing: no search running


def test_a_goal_is_logged_and_restates_the_idle_reason() -> None:
    executive = RecoveryExecutive(VEHICLE, settings())
    executive.on_odometry(0.0, rest_state())
    events(executive)
    executive.on_goal(0.5, np.array([1.0, -2.0, 5.0]))
    seen = events(executive)
    assert LogEvent(LogLevel.INFO, 'goal (1.00, -2.00, 5.00) m NED') in seen
    assert executive.mode == 'idle' and executive.reason.endswith('ready (odometry and goal '
                                                                  'received)')


def test_the_lead_is_in_node_clock_seconds_at_the_clock_rate() -> None:
    # The search's deadline is wall time; under a simulated clock running 4 times faster the
    # plan takes over 4 times as many node-clock seconds later.
    executive = RecoveryExecutive(VEHICLE, settings(), clock_rate=lambda: 4.0)
    assert executive.lead_s() == pytest.approx(4.0 * (SMALL_DEADLINE + SMALL_MARGIN))
    executive.on_goal(0.0, GOAL)
    executive.on_odometry(0.0, rest_state())
    executive.on_faults(0.0, DEAD)
    [request] = executive.take_requests()
    assert request.start_s == pytest.approx(executive.lead_s())


def test_a_fault_set_change_names_the_faulty_thrusters() -> None:
    executive = RecoveryExecutive(VEHICLE, settings())
    executive.on_faults(0.0, DEAD.with_fault(4, kind='partial', value=0.5))
    changed = "fault set changed: {'surge_port': 'dead', 'sway': 'partial'}"
    assert LogEvent(LogLevel.WARN, changed) in events(executive)
    executive.on_faults(0.1, FaultState.healthy(N))
    assert LogEvent(LogLevel.WARN, 'fault set changed: all healthy') in events(executive)


def test_the_hold_keeps_the_depth_of_the_fault_from_the_latest_odometry() -> None:
    # While the first plan is computed the vertical thrusters hold the depth the vehicle had
    # at the fault (5 m), from the latest odometry; the horizontal ones are off.
    executive = started()
    deeper = initial_state(VEHICLE, position=(0.0, 0.0, 5.3))
    executive.on_odometry(0.3, deeper)
    expected = hold_commands(VEHICLE, DEAD, deeper, 5.0)
    assert np.any(expected != 0.0)
    np.testing.assert_array_equal(executive.tick(0.4), expected)


def test_a_missing_plan_is_not_refined_in_its_last_min_replan_horizon() -> None:
    # The refinement would not finish before the mission ends: a plan predicted 1 m off is
    # refined 0.5 s into its flight, not 9 s in (the replan would start a lead later, with
    # less than min_replan_horizon_s = 2 s of the 10 s left).
    requested = []
    for flown_s in (0.5, 9.0):
        executive = started(planner=EndErrorPlanner([1.0]), replan_end_error_m=0.2,
                            min_replan_horizon_s=2.0)
        [first] = complete(executive, 0.1)
        now = first.start_s + flown_s
        executive.on_odometry(now, rest_state())
        executive.tick(now)
        requested.append([r.reason for r in executive.take_requests()])
    assert requested == [['plan ends 1.00 m from the goal'], []]


def test_a_fault_after_a_recovery_to_health_starts_afresh() -> None:
    # The fault cleared (the thruster came back), then failed again: a new plan, and the
    # current estimate of the first fault's flight is not carried into it.
    executive = started()
    complete(executive, 0.1)
    executive.on_faults(1.0, FaultState.healthy(N))
    assert executive.mode == 'idle'
    executive.on_faults(2.0, DEAD)
    assert executive.mode == 'planning'
    assert [r.kind for r in executive.take_requests()] == ['plan']
    np.testing.assert_array_equal(executive.status(2.0)['current_estimate_ned'], [0.0, 0.0, 0.0])


def fly_nmpc_in_water(executive, first, water) -> list:
    """Fly the executive's NMPC plan 6 s in a current; return (law's current, estimate) pairs."""
    state, dt, now = rest_state(), executive.settings.dt, 0.0
    seen = []
    while now < first.start_s + 6.0:
        command = executive.tick(now)
        law = executive.active.law
        if law is not None:
            seen.append((law.current_ned, executive.current_estimate()[:2]))
        assert not executive.take_requests()
        state = simulate_step(VEHICLE, DEAD, state, command, dt, current_ned=water)
        now += dt
        executive.on_odometry(now, state)
    return seen


def test_the_nmpc_flies_to_the_mission_end_in_its_plans_current() -> None:
    # The NMPC strategy: its mission end T is the plan's horizon; it keeps the current of its
    # plan while the executive's estimate moves (mpc.py: following it lost five of six mismatched
    # stuck-sway flights); it is never replanned by period (it re-solves from the odometry).
    executive = started(strategy='mpc', replan_period_s=2.0, horizon_s=8.0)
    [first] = complete(executive, 0.1)
    plan = executive.active.plan
    assert plan.strategy == 'mpc' and plan.feedback.mission_end_s == plan.setup.horizon == 8.0
    assert not plan.feedback.settings.follow_current_estimate
    water = np.array([0.0, 0.1, 0.0])
    seen = fly_nmpc_in_water(executive, first, water)
    assert seen, 'the NMPC never flew'
    for law_current, _ in seen:
        np.testing.assert_array_equal(law_current, plan.feedback.current_ned[:2])
    assert np.linalg.norm(seen[-1][1] - water[:2]) < 0.03, 'the estimate did not move'
    assert executive.active.law.mission_end_s == 8.0


def test_an_nmpc_set_to_follow_the_estimate_gets_it_every_tick() -> None:
    # follow_current_estimate: every tick gives the NMPC the executive's estimate.
    executive = started(strategy='mpc', replan_period_s=2.0, horizon_s=8.0)
    [first] = complete(executive, 0.1)
    spec = executive.active.plan.feedback
    following = dataclasses.replace(spec, settings=dataclasses.replace(
        spec.settings, follow_current_estimate=True))
    executive.active.plan = dataclasses.replace(executive.active.plan, feedback=following)
    water = np.array([0.0, 0.1, 0.0])
    seen = fly_nmpc_in_water(executive, first, water)
    for law_current, estimate in seen:
        np.testing.assert_array_equal(law_current, estimate)
    assert np.linalg.norm(seen[-1][0] - water[:2]) < 0.03, seen[-1][0]


def test_a_refined_fault_estimate_reaches_the_nmpc_at_once() -> None:
    # The NMPC's model holds the faults it was built with: a refined estimate is an update
    # whose new plan (a new controller) flies from the switch, with the plan's mission end.
    half = FaultState.healthy(N).with_fault(0, kind='partial', value=0.5)
    executive = started(strategy='mpc', faults=half, horizon_s=8.0)
    [first] = complete(executive, 0.1)
    now = first.start_s + 1.0
    executive.on_odometry(now, rest_state())
    executive.tick(now)
    refined = FaultState.healthy(N).with_fault(0, kind='partial', value=0.4)
    executive.on_faults(now, refined)
    executive.tick(now)
    [update] = executive.take_requests()
    assert update.kind == 'update'
    plan, failure = run_request(executive, update, now)
    assert not failure and plan.strategy == 'mpc' and plan.setup.faults == refined
    assert plan.feedback.mission_end_s == pytest.approx(8.0 - (update.start_s - first.start_s))


STUCK_SWAY = FaultState.healthy(N).with_fault(VEHICLE.thruster_names.index('sway'),
                                              kind='stuck', value=0.3)


@pytest.mark.parametrize('faults, unholdable, flown', [
    (STUCK_SWAY, True, 'mpc'),          # nothing opposes the stuck sway force: the NMPC
    (STUCK_SWAY, False, 'portfolio'),   # the rule off: the portfolio as for any fault set
    (DEAD, True, 'portfolio'),          # the thrusters left hold position: the portfolio
])
def test_auto_flies_the_nmpc_where_nothing_can_hold_position(faults, unholdable, flown) -> None:
    pytest.importorskip('casadi')
    executive = started(faults=faults, strategy='auto', mpc_unholdable=unholdable)
    [request] = complete(executive, 0.1)
    plan = executive.active.plan
    assert (plan.strategy == 'mpc') == (flown == 'mpc'), plan.strategy_label
    # The NMPC needs no policy search (a token one); the portfolio searched.
    assert request.searched == (flown == 'portfolio')
    if flown == 'mpc':
        assert plan.feedback.mission_end_s == plan.setup.horizon


def test_the_nmpc_rule_is_for_auto_only() -> None:
    for strategy in ('paper', 'paper_refined', 'top1', 'reallocation', 'tracking'):
        chosen = settings(strategy=strategy, mpc_unholdable=True).for_faults(VEHICLE, STUCK_SWAY)
        assert chosen.strategy == strategy
