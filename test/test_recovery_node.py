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

"""Topic-level tests of recovery_node on real rclpy: parameters, planning, failures, input."""

import json
import math
import signal
import threading
import time

from auv_fault_recovery import conversions
from auv_fault_recovery.core.control import ReallocationFeedback
from auv_fault_recovery.core.model import FaultState, load_default_vehicle
from auv_fault_recovery.core.planning import PlanRecord, save_plan_library
from auv_fault_recovery.core.sim import initial_state, RolloutSetup
from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry, Path
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import qos_profile_sensor_data
from std_msgs.msg import Float64MultiArray, String

from auv_fault_recovery.recovery_node import LATCHED, RecoveryNode  # noqa: I100

VEHICLE = load_default_vehicle()
NAMES = VEHICLE.thruster_names
# A small, fast search: these tests are about the node, not about plan quality.
# The stand-in vehicle below does not follow the plan, and 30 generations give a rough plan: no
# replans on deviation or on the plan's end (each tested apart).
QUICK = ['-p', 'max_generations:=30', '-p', 'deadline_s:=2.0', '-p', 'start_margin_s:=0.3',
         '-p', 'horizon_s:=20.0', '-p', 'threads:=1', '-p', 'replan_deviation_m:=0.0',
         '-p', 'replan_end_error_m:=0.0']


class Vehicle:
    """A stand-in for the mock vehicle: odometry of a vehicle at rest, faults and a goal."""

    def __init__(self, probe, state: np.ndarray | None = None, rate_hz: float = 20.0) -> None:
        self.probe = probe
        self.state = initial_state(VEHICLE, position=(0.0, 0.0, 5.0)) if state is None \
            else state
        self.odometry = probe.node.create_publisher(Odometry, 'odometry',
                                                    qos_profile_sensor_data)
        self.faults = probe.node.create_publisher(Float64MultiArray, 'thruster_faults',
                                                  LATCHED)
        self.goal = probe.node.create_publisher(conversions.PointStamped, 'goal', LATCHED)
        probe.node.create_timer(1.0 / rate_hz, self.publish_odometry)

    def publish_odometry(self) -> None:
        self.odometry.publish(conversions.state_to_odometry(
            self.state, self.probe.node.get_clock().now().to_msg()))

    def publish_goal(self, x: float, y: float, frame: str = conversions.WORLD_FRAME) -> None:
        msg = conversions.goal_to_msg((x, y, 5.0), Time())
        msg.header.frame_id = frame
        self.goal.publish(msg)

    def publish_faults(self, faults: FaultState) -> None:
        self.faults.publish(conversions.fault_state_to_msg(faults, NAMES))


def statuses(inbox) -> list:
    return [json.loads(m.data) for m in inbox.snapshot()]


def states(inbox) -> list:
    return [s['state'] for s in statuses(inbox)]


def set_parameters(probe, client: AsyncParameterClient, **values):
    future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    assert probe.wait_for(future.done, 10.0)
    return future.result().results


@pytest.fixture
def recovery(probe, start_node):
    """Start recovery_node as its console script; return (process, parameter client)."""
    process = start_node('recovery_node', *QUICK)
    assert probe.wait_for_node_ready('recovery_node', 30.0)
    client = AsyncParameterClient(probe.node, 'recovery_node')
    assert client.wait_for_services(10.0)
    return process, client


def test_parameters_are_tuned_through_the_services_and_used_by_the_next_plan(
        probe, recovery) -> None:
    process, client = recovery
    results = set_parameters(probe, client, alpha=0.25, n_top=3)
    assert all(r.successful for r in results)
    rejected = set_parameters(probe, client, alpha=1.5)[0]
    assert not rejected.successful
    assert 'alpha' in rejected.reason or 'range' in rejected.reason
    bad_horizon = set_parameters(probe, client, dt_s=0.07)[0]
    assert not bad_horizon.successful and 'whole number' in bad_horizon.reason
    read_only = set_parameters(probe, client, vehicle_config='/tmp/other.yaml')[0]
    assert not read_only.successful
    future = client.get_parameters(['alpha', 'n_top'])
    assert probe.wait_for(future.done, 10.0)
    assert [v.double_value for v in future.result().values][:1] == [0.25]

    plans = probe.subscribe('recovery/plan', String, LATCHED)
    vehicle = Vehicle(probe)
    vehicle.publish_goal(3.0, 0.0)
    vehicle.publish_faults(FaultState.with_dead(5, [0]))
    assert plans.wait_for_count(1, 60.0)
    plan = json.loads(plans.snapshot()[-1].data)
    assert plan['alpha'] == 0.25
    assert 1 <= len(plan['candidates']) <= 3
    assert plan['driven_thrusters'] == ['surge_starboard', 'sway']
    assert process.poll() is None


def test_fault_gives_hold_then_plan_setpoints_then_done(probe, recovery) -> None:
    process, client = recovery
    set_parameters(probe, client, horizon_s=4.0)
    status = probe.subscribe('recovery/status', String, LATCHED)
    plans = probe.subscribe('recovery/plan', String, LATCHED)
    paths = probe.subscribe('recovery/path', Path, LATCHED)
    setpoints = probe.subscribe('thruster_setpoints', Float64MultiArray, 10)
    vehicle = Vehicle(probe)
    vehicle.publish_goal(1.0, 0.5)
    assert status.wait_for(lambda msgs: msgs and json.loads(msgs[-1].data)['state'] == 'idle',
                           10.0)
    vehicle.publish_faults(FaultState.with_dead(5, [0]))
    assert status.wait_for(lambda _: 'done' in states(status), 60.0)
    seen = [s for i, s in enumerate(states(status)) if i == 0 or s != states(status)[i - 1]]
    assert seen[-3:] == ['planning', 'executing', 'done']
    plan = json.loads(plans.snapshot()[-1].data)
    assert len(paths.snapshot()[-1].poses) == round(4.0 / plan['dt_s']) + 1
    commands = np.array([m.data for m in setpoints.snapshot()])
    assert commands.shape[1] == 5
    assert np.all(commands[:, 0] == 0.0)              # the dead thruster is never commanded
    assert np.any(np.abs(commands[:, [1, 4]]) > 0.0)  # the driven ones are
    assert np.all(commands[:, 1] <= 1.0) and np.all(np.abs(commands[:, 4]) <= 0.5)
    assert process.poll() is None


def recovery_statuses(inbox) -> list:
    """Return the recovery node's /diagnostics statuses as (level, message, key-values)."""
    return [(s.level, s.message, {kv.key: kv.value for kv in s.values})
            for a in inbox.snapshot() for s in a.status if s.name == '/recovery_node: recovery']


def test_the_joint_trajectory_is_the_setpoints_the_open_loop_plan_flies(probe, recovery) -> None:
    """
    recovery/trajectory: one point per plan step at k dt, the commands of the plan's JSON.

    Open loop (strategy paper): every thruster_setpoints message while the plan flies carries,
    on the driven thrusters, one point of the trajectory, and the points come in order. The
    recovery state is on /diagnostics too, its key-values the status' (mode, strategy,
    distance, reason).
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from trajectory_msgs.msg import JointTrajectory

    process, client = recovery
    results = set_parameters(probe, client, horizon_s=4.0, strategy='paper')
    assert all(r.successful for r in results)
    status = probe.subscribe('recovery/status', String, LATCHED)
    plans = probe.subscribe('recovery/plan', String, LATCHED)
    trajectories = probe.subscribe('recovery/trajectory', JointTrajectory, LATCHED)
    setpoints = probe.subscribe('thruster_setpoints', Float64MultiArray, 200)
    diagnostics = probe.subscribe('/diagnostics', DiagnosticArray, 100)
    vehicle = Vehicle(probe)
    vehicle.publish_goal(1.0, 0.5)
    assert status.wait_for(lambda msgs: msgs and 'ready' in json.loads(msgs[-1].data)['reason'],
                           10.0)
    vehicle.publish_faults(FaultState.with_dead(5, [0]))
    assert status.wait_for(lambda _: 'done' in states(status), 60.0)
    assert trajectories.wait_for_count(1, 10.0)
    plan = json.loads(plans.snapshot()[-1].data)
    trajectory = trajectories.snapshot()[-1]
    names, times, positions = conversions.trajectory_from_msg(trajectory)
    assert names == plan['driven_thrusters'] == ['surge_starboard', 'sway']
    driven = [NAMES.index(name) for name in names]
    steps = round(4.0 / plan['dt_s'])
    assert positions.shape == (steps, 2)
    np.testing.assert_allclose(times, np.arange(steps) * plan['dt_s'], rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(positions, np.array(plan['setpoints'])[:, driven], rtol=0.0,
                               atol=1e-12)
    stamp = trajectory.header.stamp.sec + trajectory.header.stamp.nanosec * 1e-9
    assert abs(stamp - plan['start_time_s']) < 1e-6
    flown = []
    for msg in setpoints.snapshot():
        matches = np.flatnonzero(np.all(np.abs(positions - np.array(msg.data)[driven]) < 1e-12,
                                        axis=1))
        if matches.size:
            flown.append(int(matches[0]))
    assert len(set(flown)) >= 2, flown
    assert flown == sorted(flown), flown

    assert probe.wait_for(lambda: any(values['mode'] == 'done'
                                      for _, _, values in recovery_statuses(diagnostics)), 10.0)
    seen = recovery_statuses(diagnostics)
    modes = [values['mode'] for _, _, values in seen]
    assert {'idle', 'planning', 'executing', 'done'} <= set(modes), modes
    level, message, values = next(entry for entry in seen if entry[2]['mode'] == 'done')
    assert level == DiagnosticStatus.OK and message.startswith('done: plan finished')
    assert values['strategy'] == plan['strategy_label']
    assert abs(float(values['distance_to_goal_m']) - np.hypot(1.0, 0.5)) < 0.05
    assert values['reason'].startswith('plan finished') and values['faults'].startswith('dead')
    assert all(level == DiagnosticStatus.WARN for level, _, values in seen
               if values['mode'] in ('planning', 'executing'))
    assert process.poll() is None


def test_unsteerable_fault_set_fails_with_reason_and_zero_setpoints(probe, recovery) -> None:
    status = probe.subscribe('recovery/status', String, LATCHED)
    setpoints = probe.subscribe('thruster_setpoints', Float64MultiArray, 10)
    vehicle = Vehicle(probe)
    vehicle.publish_goal(3.0, 0.0)
    vehicle.publish_faults(FaultState.with_dead(5, [0, 1, 4]))
    assert status.wait_for(lambda _: 'failed' in states(status), 30.0)
    failed = [s for s in statuses(status) if s['state'] == 'failed'][-1]
    assert 'infeasible' in failed['reason']
    count = len(setpoints.snapshot())
    assert setpoints.wait_for_count(count + 3, 10.0)
    assert all(np.all(np.array(m.data)[[0, 1, 4]] == 0.0) for m in setpoints.snapshot())
    assert recovery[0].poll() is None


def test_malformed_input_is_ignored_and_the_node_lives_on(probe, recovery) -> None:
    process, client = recovery
    status = probe.subscribe('recovery/status', String, LATCHED)
    vehicle = Vehicle(probe)
    vehicle.state = vehicle.state.copy()
    vehicle.state[0] = math.nan                            # NaN odometry
    wrong = Float64MultiArray(data=[1.0, 0.0])             # wrong-length fault array
    vehicle.faults.publish(wrong)
    vehicle.publish_goal(3.0, 0.0, frame='odom')           # a goal in an unknown frame
    bad_nan = conversions.fault_state_to_msg(FaultState.with_dead(5, [0]), NAMES)
    bad_nan.data[0] = math.nan
    vehicle.faults.publish(bad_nan)
    assert probe.wait_for_node_ready('recovery_node', 10.0)
    assert status.wait_for_count(1, 10.0)
    assert all(s['state'] == 'idle' for s in statuses(status))
    vehicle.state = initial_state(VEHICLE, position=(0.0, 0.0, 5.0))
    vehicle.publish_goal(3.0, 0.0)
    vehicle.publish_faults(FaultState.with_dead(5, [0]))
    assert status.wait_for(lambda _: 'planning' in states(status), 30.0)
    assert process.poll() is None


def test_sigint_during_planning_exits_cleanly(probe, start_node) -> None:
    process = start_node('recovery_node', '-p', 'max_generations:=1000000', '-p',
                         'deadline_s:=60.0', '-p', 'threads:=1')
    assert probe.wait_for_node_ready('recovery_node', 30.0)
    status = probe.subscribe('recovery/status', String, LATCHED)
    vehicle = Vehicle(probe)
    vehicle.publish_goal(3.0, 0.0)
    vehicle.publish_faults(FaultState.with_dead(5, [0]))
    assert status.wait_for(lambda _: 'planning' in states(status), 30.0)
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=15.0) == 0


def test_executor_stays_responsive_while_planning(probe) -> None:
    """
    In-process node: odometry callbacks keep coming and parameters are answered.

    A search that held the executor would stall the odometry callbacks (100 Hz) for its whole
    4 s deadline; the test asserts no gap of a quarter of that, which separates "blocked" from
    scheduling noise on 2 busy cores. The latency figure itself (the issue's 50 ms bound on
    the largest gap; 13 to 17 ms measured on an idle machine of the CI kind, 56 ms with eight
    other processes busy) is a benchmark: bench/bench_responsiveness.py prints it.
    """
    context = rclpy.Context()
    rclpy.init(context=context)
    # No refinement: the search itself fills the deadline (it would get half of it).
    node = RecoveryNode(context=context, parameter_overrides=[
        Parameter('max_generations', value=1000000), Parameter('deadline_s', value=4.0),
        Parameter('threads', value=1), Parameter('refine', value=False)])
    node.warm_up()
    arrivals: list = []
    original = node._on_odometry

    def timed(msg) -> None:
        arrivals.append(time.monotonic())
        original(msg)

    node._on_odometry = timed
    node.destroy_subscription(next(s for s in node.subscriptions if s.topic_name == '/odometry'))
    node.create_subscription(Odometry, 'odometry', lambda m: node._on_odometry(m),
                             qos_profile_sensor_data)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        status = probe.subscribe('recovery/status', String, LATCHED)
        vehicle = Vehicle(probe, rate_hz=100.0)
        assert probe.wait_for(lambda: len(arrivals) > 10, 10.0)
        vehicle.publish_goal(3.0, 0.0)
        vehicle.publish_faults(FaultState.with_dead(5, [0]))
        assert status.wait_for(lambda _: 'planning' in states(status), 10.0)
        planning_from = time.monotonic()
        client = AsyncParameterClient(probe.node, 'recovery_node')
        assert client.wait_for_services(5.0)
        future = client.get_parameters(['alpha'])
        assert probe.wait_for(future.done, 2.0)
        answered_while_planning = states(status)[-1] == 'planning'
        # The planning window, from the status: the search's end, not a fixed wait.
        assert status.wait_for(lambda _: states(status)[-1] != 'planning', 30.0)
        planning_to = time.monotonic()
        assert answered_while_planning
        # Long enough that an executor held by the search would show a gap of over 1 s.
        assert planning_to - planning_from > 2.0
        during = np.diff([t for t in arrivals if planning_from <= t <= planning_to])
        assert len(during) > 100
        assert np.max(during) < 1.0, f'largest odometry callback gap {np.max(during):.3f} s'
    finally:
        # The spinner stops before the node goes: a callback of a destroyed node would raise.
        executor.shutdown()
        spinner.join(timeout=10.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def plan_messages(inbox) -> list:
    return [json.loads(m.data) for m in inbox.snapshot()]


def test_replans_at_the_period_and_hands_over_bumplessly(probe, start_node) -> None:
    # The covariance-selected open-loop policy, replanned (strategy paper flies one plan):
    # the commands are the plans' own setpoints.
    process = start_node('recovery_node', *QUICK, '-p', 'strategy:=paper_refined', '-p',
                         'replan_period_s:=2.0', '-p',
                         'horizon_s:=30.0', '-p', 'deadline_s:=0.5', '-p',
                         'start_margin_s:=0.3')
    assert probe.wait_for_node_ready('recovery_node', 30.0)
    plans = probe.subscribe('recovery/plan', String, LATCHED)
    setpoints = probe.subscribe('thruster_setpoints', Float64MultiArray, 50)
    arrivals: list = []
    probe.node.create_subscription(
        Float64MultiArray, 'thruster_setpoints',
        lambda m: arrivals.append((probe.node.get_clock().now().nanoseconds * 1e-9,
                                   np.array(m.data))), 50)
    vehicle = Vehicle(probe)
    vehicle.publish_goal(3.0, 0.0)
    vehicle.publish_faults(FaultState.with_dead(5, [0]))
    assert plans.wait_for(lambda _: len(plan_messages(plans)) >= 4, 60.0)
    history = plan_messages(plans)
    starts = np.array([p['start_time_s'] for p in history])
    assert np.all(np.diff(starts) > 1.5) and np.all(np.diff(starts) < 3.5)
    # Each replan covers the remaining horizon of the first plan.
    first_end = history[0]['start_time_s'] + history[0]['horizon_s']
    for later in history[1:]:
        assert later['start_time_s'] + later['horizon_s'] == pytest.approx(first_end, abs=0.15)
    # Bumpless: around each switch the driven commands go from the old plan's to the new
    # plan's, never through the hold (zeros).
    driven = history[0]['driven']
    times = np.array([t for t, _ in arrivals])
    commands = np.array([c for _, c in arrivals])
    flying = times > history[0]['start_time_s'] + 0.05
    assert np.all(np.any(commands[flying][:, driven] != 0.0, axis=1))
    for old, new in zip(history, history[1:]):
        switch = new['start_time_s']
        after = np.flatnonzero(times >= switch)
        before = np.flatnonzero(times < switch)
        if len(after) == 0 or len(before) == 0:
            continue
        jump = np.abs(commands[after[0], driven] - commands[before[-1], driven])
        first_step = np.array(new['setpoints'][0])[driven]
        old_step = np.array(old['setpoints'][min(len(old['setpoints']) - 1, int(round(
            (switch - old['start_time_s']) / old['dt_s'])))])[driven]
        # What the new plan asks at its first step, plus what either plan moves in one
        # control period (0.1 s) of its own.
        allowance = np.abs(first_step - old_step) + 0.2
        assert np.all(jump <= allowance)
    assert process.poll() is None and setpoints.snapshot()


def test_a_feedback_strategy_flies_from_the_odometry_and_hands_over_bumplessly(
        probe, start_node) -> None:
    process = start_node('recovery_node', *QUICK, '-p', 'strategy:=reallocation', '-p',
                         'replan_period_s:=2.0')
    assert probe.wait_for_node_ready('recovery_node', 30.0)
    plans = probe.subscribe('recovery/plan', String, LATCHED)
    arrivals: list = []
    probe.node.create_subscription(
        Float64MultiArray, 'thruster_setpoints',
        lambda m: arrivals.append((probe.node.get_clock().now().nanoseconds * 1e-9,
                                   np.array(m.data))), 50)
    vehicle = Vehicle(probe)            # stands still: the law sees the same state throughout
    vehicle.publish_goal(3.0, 0.0)
    faults = FaultState.with_dead(5, [0])
    vehicle.publish_faults(faults)
    assert plans.wait_for(lambda _: len(plan_messages(plans)) >= 3, 60.0)
    history = plan_messages(plans)
    assert {p['strategy'] for p in history} == {'reallocation'}
    # From the first plan's start on, through every hand-over, the setpoints are the law's
    # command for the odometry: never the hold, never a jump.
    expected = ReallocationFeedback(VEHICLE, faults, (3.0, 0.0, 5.0), 5.0).command(
        0.0, vehicle.state)
    flying = [c for t, c in arrivals if t > history[0]['start_time_s'] + 0.1]
    assert len(flying) > 20
    np.testing.assert_allclose(np.array(flying), np.tile(expected, (len(flying), 1)),
                               atol=1e-6)
    assert np.any(expected[[1, 4]] != 0.0)
    assert process.poll() is None


def test_replans_when_the_vehicle_leaves_the_predicted_path(probe, start_node) -> None:
    start_node('recovery_node', *QUICK, '-p', 'replan_deviation_m:=0.05', '-p',
               'horizon_s:=30.0')
    assert probe.wait_for_node_ready('recovery_node', 30.0)
    status = probe.subscribe('recovery/status', String, LATCHED)
    vehicle = Vehicle(probe)           # stays where it is: it does not follow the plan
    vehicle.publish_goal(3.0, 0.0)
    vehicle.publish_faults(FaultState.with_dead(5, [0]))
    assert status.wait_for(lambda _: any(s.get('replans', 0) >= 1 for s in statuses(status)),
                           60.0)
    reasons = {s.get('last_replan_reason', '') for s in statuses(status)}
    assert any(r.startswith('deviation') for r in reasons)


def test_a_plan_predicted_to_miss_the_goal_is_refined_while_it_flies(probe, start_node) -> None:
    start_node('recovery_node', *QUICK, '-p', 'replan_end_error_m:=0.01', '-p',
               'horizon_s:=30.0', '-p', 'max_generations:=3', '-p', 'strategy:=paper_refined',
               '-p',
               'refine:=false', '-p', 'feedback_seed:=false')   # DE alone, far from done
    assert probe.wait_for_node_ready('recovery_node', 30.0)
    status = probe.subscribe('recovery/status', String, LATCHED)
    plans = probe.subscribe('recovery/plan', String, LATCHED)
    vehicle = Vehicle(probe)
    vehicle.publish_goal(3.0, 0.0)
    vehicle.publish_faults(FaultState.with_dead(5, [0]))
    assert plans.wait_for_count(2, 60.0)
    first, second = plan_messages(plans)[:2]
    assert first['predicted_final_error_m'] > 0.01      # 3 generations: far off
    reasons = {s.get('last_replan_reason', '') for s in statuses(status)}
    assert any(r.startswith('plan ends') for r in reasons), reasons
    # The refinement continues the running plan's policy time and basis.
    assert second['basis_horizon_s'] == first['basis_horizon_s'] == 30.0
    assert second['basis_offset_s'] == pytest.approx(second['start_time_s'] -
                                                     first['start_time_s'])


def test_a_partial_fault_is_planned_with_not_dropped(probe, recovery) -> None:
    plans = probe.subscribe('recovery/plan', String, LATCHED)
    vehicle = Vehicle(probe)
    vehicle.publish_goal(3.0, 0.0)
    vehicle.publish_faults(FaultState.healthy(5).with_fault(0, kind='partial', value=0.5))
    assert plans.wait_for_count(1, 60.0)
    plan = plan_messages(plans)[-1]
    assert plan['driven_thrusters'] == ['surge_port', 'surge_starboard', 'sway']
    assert len(plan['theta']) == 3 * 8


def test_a_second_failure_replans_and_an_unsteerable_one_fails_safe(probe, recovery) -> None:
    status = probe.subscribe('recovery/status', String, LATCHED)
    plans = probe.subscribe('recovery/plan', String, LATCHED)
    setpoints = probe.subscribe('thruster_setpoints', Float64MultiArray, 50)
    vehicle = Vehicle(probe)
    vehicle.publish_goal(3.0, 0.0)
    first = FaultState.with_dead(5, [0])
    vehicle.publish_faults(first)
    assert status.wait_for(lambda _: 'executing' in states(status), 60.0)
    second = first.with_fault(1, kind='partial', value=0.5)   # the other surge at half thrust
    vehicle.publish_faults(second)
    assert plans.wait_for(lambda _: len(plan_messages(plans)) >= 2, 60.0)
    assert plan_messages(plans)[-1]['driven_thrusters'] == ['surge_starboard', 'sway']
    assert status.wait_for(lambda _: states(status)[-1] == 'executing', 60.0)
    vehicle.publish_faults(second.with_fault(4, kind='dead'))   # one thruster left: unsteerable
    assert status.wait_for(lambda _: states(status)[-1] == 'failed', 30.0)
    reason = statuses(status)[-1]['reason']
    assert 'infeasible' in reason and 'lost directions' in reason
    assert 'fallback (surface): surfacing at 0.1 m/s' in reason      # the default fallback
    # The fallback at topic level: no horizontal thrust; the vertical thrusters take the
    # vehicle up (the depth reference rising above the 5 m it reports).
    count = len(setpoints.snapshot())
    assert setpoints.wait_for_count(count + 3, 10.0)
    sent = np.array([m.data for m in setpoints.snapshot()[count:]])
    horizontal = list(VEHICLE.indices_in_group('horizontal'))
    vertical = list(VEHICLE.indices_in_group('vertical'))
    np.testing.assert_array_equal(sent[:, horizontal], 0.0)
    assert np.any(sent[:, vertical] != 0.0)


def test_a_plan_library_file_warm_starts_and_a_bad_one_is_reported(tmp_path, ros_context):
    setup = RolloutSetup(VEHICLE, FaultState.with_dead(5, [0]),
                         tuple(initial_state(VEHICLE, position=(0.0, 0.0, 5.0))), (3.0, 0.0))
    good = save_plan_library(tmp_path / 'plans.json', [
        PlanRecord.from_setup(setup, np.full(setup.parameter_count, 0.1), source='test')],
        vehicle=VEHICLE.name)
    bad = tmp_path / 'broken.json'
    bad.write_text('{"format": "something else"}')
    for path, expected in ((good, 1), (bad, 0)):
        node = RecoveryNode(context=ros_context, parameter_overrides=[
            Parameter('plan_library_file', value=str(path))])
        try:
            found = node._executive.library.lookup(setup)
            assert len(found) == expected
            if expected:
                np.testing.assert_array_equal(found[0], np.full(setup.parameter_count, 0.1))
        finally:
            node.destroy_node()
