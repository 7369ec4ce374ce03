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
from auv_fault_recovery.core.faults import FaultState
from auv_fault_recovery.core.rollout import initial_state
from auv_fault_recovery.core.vehicle import load_default_vehicle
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
QUICK = ['-p', 'max_generations:=30', '-p', 'deadline_s:=2.0', '-p', 'start_margin_s:=0.3',
         '-p', 'horizon_s:=20.0', '-p', 'threads:=1']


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
    vehicle.publish_goal(3.0, 0.0, frame='map')            # a goal in another frame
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
    """In-process node: odometry callbacks keep coming and parameters are answered."""
    context = rclpy.Context()
    rclpy.init(context=context)
    node = RecoveryNode(context=context, parameter_overrides=[
        Parameter('max_generations', value=1000000), Parameter('deadline_s', value=4.0),
        Parameter('threads', value=2)])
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
        assert probe.wait_for(lambda: time.monotonic() - planning_from > 2.0, 5.0)
        assert states(status)[-1] == 'planning'
        during = np.array([t for t in arrivals if t >= planning_from])
        assert len(during) > 50
        assert np.max(np.diff(during)) < 0.05
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        spinner.join(timeout=10.0)
