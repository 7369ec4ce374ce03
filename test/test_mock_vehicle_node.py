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
Topic-level tests of mock_vehicle_node: the console script on loopback DDS, probed with rclpy.

Each test starts the node in a namespace of its own, faster than real time, and waits on message
conditions with timeouts. Odometry stamps are the node's sim time (k steps of 1 / rate_hz), so
the core model can be replayed step for step against them.
"""

from collections.abc import Callable
from collections.abc import Iterator
import dataclasses
from pathlib import Path
import re
from typing import Any

from auv_fault_recovery.core.control import NominalController
from auv_fault_recovery.core.model import dynamics, FaultState, load_default_vehicle
from auv_fault_recovery.core.sim import rollout
from node_process import get_parameter, namespace_for, NodeProcess, set_parameters
import numpy as np
import pytest
from repo_paths import REPO_ROOT

pytestmark = pytest.mark.ros

NODE = 'mock_vehicle_node'
RATE_HZ = 50.0
STEP_NS = int(round(1e9 / RATE_HZ))
RTF = 20.0                  # sim s per wall s in these tests (the node reaches ~25)
STARTUP_TIMEOUT_S = 30.0
WAIT_S = 30.0               # wall-time bound of every wait on a message condition
VEHICLE = load_default_vehicle()
N = VEHICLE.thruster_count
STATE_SIZE = dynamics.STATE_ROTOR_OFFSET   # what odometry carries: pose and body velocity
QUIET = {                   # no noise at all: the node must follow the core model exactly
    'command_noise_std': 0.0, 'position_noise_std': 0.0, 'orientation_noise_std': 0.0,
    'linear_velocity_noise_std': 0.0, 'angular_velocity_noise_std': 0.0,
    'thrust_noise_std': 0.0,
}


@pytest.fixture
def vehicle(request, tmp_path: Path, probe) -> Iterator[Callable[..., NodeProcess]]:
    """Return start(params_file=None, **params): the node in its own namespace, up and running."""
    started: list[NodeProcess] = []
    namespace = namespace_for(request)

    def start(params_file: Path | None = None, **params: Any) -> NodeProcess:
        params.setdefault('real_time_factor', RTF)
        params.setdefault('publish_clock', False)
        process = NodeProcess(NODE, f'{namespace}_{len(started)}',
                              tmp_path / f'node{len(started)}.log', params, params_file)
        started.append(process)
        assert probe.wait_for_node(process.name, STARTUP_TIMEOUT_S), (
            f'{process.name} not up (exit {process.proc.poll()}):\n{process.log()}')
        return process

    yield start
    for process in started:
        if process.proc.poll() is None:
            process.stop()


def stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def odometry_state(msg: Any) -> np.ndarray:
    """Return (x, y, z, qw, qx, qy, qz, u, v, w, p, q, r) of an Odometry message."""
    pose, twist = msg.pose.pose, msg.twist.twist
    return np.array([pose.position.x, pose.position.y, pose.position.z, pose.orientation.w,
                     pose.orientation.x, pose.orientation.y, pose.orientation.z,
                     twist.linear.x, twist.linear.y, twist.linear.z, twist.angular.x,
                     twist.angular.y, twist.angular.z])


def subscribe_odometry(probe, node: NodeProcess):
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy

    # Best effort like the publisher, with a deep queue so that a busy probe drops nothing.
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT)
    return probe.subscribe(node.topic('odometry'), Odometry, qos)


def subscribe_thruster_state(probe, node: NodeProcess):
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    from sensor_msgs.msg import JointState

    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT)
    return probe.subscribe(node.topic('thruster_state'), JointState, qos)


def subscribe_mode(probe, node: NodeProcess):
    from rclpy.qos import DurabilityPolicy
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    from std_msgs.msg import String

    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return probe.subscribe(node.topic('control_mode'), String, qos)


class SetpointStream:
    """Publishes a constant setpoint from a probe timer until stopped."""

    def __init__(self, probe, node: NodeProcess, values, period_s: float = 0.01) -> None:
        from auv_fault_recovery.conversions import array_msg
        from rclpy.qos import DurabilityPolicy
        from rclpy.qos import QoSProfile
        from rclpy.qos import ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self.probe = probe
        self.publisher = probe.node.create_publisher(
            Float64MultiArray, node.topic('thruster_setpoints'), qos)
        self.msg = array_msg(values, VEHICLE.thruster_names)
        self.timer = probe.node.create_timer(period_s, lambda: self.publisher.publish(self.msg))

    def stop(self) -> None:
        self.timer.cancel()
        self.probe.node.destroy_timer(self.timer)


def last_is(data: str) -> Callable[[list], bool]:
    """Return a predicate: the last String message received is `data`."""
    return lambda msgs: bool(msgs) and msgs[-1].data == data


def latest_stamp(inbox) -> int:
    messages = inbox.snapshot()
    return stamp_ns(messages[-1]) if messages else -1


def wait_for_sim_time(inbox, sim_ns: int, timeout: float = WAIT_S) -> bool:
    """Wait until an odometry message stamped at or after sim_ns has arrived."""
    return inbox.wait_for(lambda msgs: bool(msgs) and stamp_ns(msgs[-1]) >= sim_ns, timeout)


def replay(vehicle, start: np.ndarray, steps: int, current=None, setpoint=None) -> np.ndarray:
    """
    Return the core model's full states over `steps` steps from `start`.

    The command is the constant setpoint or, without one, the node's nominal controller (on the
    planning model, toward the start position, as the node runs it before any setpoint).
    """
    controller = NominalController(VEHICLE)
    goal = np.array(start[:3])
    state = np.array(start)
    states = [state]
    for _ in range(steps):
        command = controller.command(state, goal) if setpoint is None else setpoint
        state = rollout.simulate_step(vehicle, FaultState.healthy(N), state, command,
                                      STEP_NS * 1e-9, current)
        states.append(state)
    return np.array(states)


def mismatched(damping_scale: float, thrust_scale: float):
    """Return the planning model with scaled damping and thrust, built here independently."""
    return dataclasses.replace(
        VEHICLE,
        linear_damping=tuple(np.array(VEHICLE.linear_damping) * damping_scale),
        quadratic_damping=tuple(np.array(VEHICLE.quadratic_damping) * damping_scale),
        thrusters=tuple(dataclasses.replace(t, max_thrust=t.max_thrust * thrust_scale)
                        for t in VEHICLE.thrusters))


@pytest.mark.parametrize('truth', [
    {},
    {'damping_scale': 1.5, 'thrust_scale': 0.8, 'current_north': 0.2, 'current_east': -0.1},
], ids=['nominal_model', 'mismatch_and_current'])
def test_constant_setpoint_moves_it_as_the_core_model_predicts(vehicle, probe, truth) -> None:
    node = vehicle(setpoint_timeout_s=30.0, **QUIET, **truth)
    odometry = subscribe_odometry(probe, node)
    mode = subscribe_mode(probe, node)
    assert wait_for_sim_time(odometry, 0), 'no odometry'
    setpoint = np.zeros(N)
    setpoint[VEHICLE.thruster_names.index('surge_starboard')] = 0.5
    stream = SetpointStream(probe, node, setpoint)
    assert mode.wait_for(last_is('recovery'), WAIT_S)
    duration_steps = int(10.0 * RATE_HZ)
    assert wait_for_sim_time(odometry, latest_stamp(odometry) + (duration_steps + 10) * STEP_NS)
    stream.stop()

    # Replay the core model: the nominal controller from the start until the node switched to
    # the setpoint, then the setpoint. The switch is the step where the odometry leaves the
    # nominal replay; of the steps a dropped message leaves open, take the one that matches,
    # then demand a tight match over the next 10 s.
    model = mismatched(truth.get('damping_scale', 1.0), truth.get('thrust_scale', 1.0))
    current = np.array([truth.get('current_north', 0.0), truth.get('current_east', 0.0), 0.0]) \
        if truth else None
    measured = {stamp_ns(m) // STEP_NS: odometry_state(m) for m in odometry.snapshot()}
    last_k = max(measured)
    nominal = replay(model, rollout.initial_state(VEHICLE), last_k, current)
    switched = [k for k in sorted(measured)
                if np.abs(measured[k] - nominal[k, :STATE_SIZE]).max() > 1e-9]
    assert switched, 'the setpoint never took effect'
    first = switched[0]
    last_nominal = max((k for k in measured if k < first), default=0)

    def under_setpoint(k0: int) -> np.ndarray:
        return replay(model, nominal[k0], duration_steps, current, setpoint)

    candidates = {k0: under_setpoint(k0) for k0 in range(last_nominal, first)}
    switch = min(candidates, key=lambda k0: np.abs(
        measured[first] - candidates[k0][first - k0, :STATE_SIZE]).max())
    expected = candidates[switch][:, :STATE_SIZE]
    compared = 0
    for k, state in measured.items():
        if switch < k <= switch + duration_steps:
            np.testing.assert_allclose(state, expected[k - switch], rtol=0.0, atol=1e-7,
                                       err_msg=f'{k - switch} steps under the setpoint')
            compared += 1
    assert compared > 0.5 * duration_steps
    # It really moved: metres in 10 s, and it turns to port (one surge thruster on starboard).
    final, begin = expected[duration_steps], expected[0]
    assert np.hypot(*(final[:2] - begin[:2])) > 1.0
    assert dynamics.quaternion_to_euler(final[3:7])[2] < -0.1


def test_stale_setpoints_give_zero_commands_and_the_vehicle_slows(vehicle, probe) -> None:
    node = vehicle(setpoint_timeout_s=5.0, **QUIET)
    odometry = subscribe_odometry(probe, node)
    commands = subscribe_thruster_state(probe, node)
    mode = subscribe_mode(probe, node)
    setpoint = np.array([0.6, 0.6, 0.0, 0.0, 0.0])
    stream = SetpointStream(probe, node, setpoint)
    assert odometry.wait_for(lambda msgs: msgs and odometry_state(msgs[-1])[7] > 0.3, WAIT_S)
    assert np.allclose(commands.snapshot()[-1].position, setpoint)
    stream.stop()

    assert mode.wait_for(last_is('stopped'), WAIT_S)
    assert commands.wait_for(lambda msgs: np.all(np.array(msgs[-1].position) == 0.0), WAIT_S)
    stop_state = odometry_state(odometry.snapshot()[-1])
    assert wait_for_sim_time(odometry, latest_stamp(odometry) + 5 * 1_000_000_000)
    later = odometry_state(odometry.snapshot()[-1])
    assert later[7] < 0.5 * stop_state[7]
    # Zero stays zero: never the last setpoint again.
    last = commands.snapshot()[-20:]
    assert len(last) == 20 and all(np.all(np.array(m.position) == 0.0) for m in last)
    # Fresh setpoints take over again.
    stream = SetpointStream(probe, node, setpoint)
    assert mode.wait_for(last_is('recovery'), WAIT_S)
    stream.stop()


def test_accept_setpoints_false_hands_control_back_to_the_nominal_controller(
        vehicle, probe) -> None:
    node = vehicle(**QUIET)
    mode = subscribe_mode(probe, node)
    setpoint = np.array([0.6, 0.6, 0.0, 0.0, 0.0])
    stream = SetpointStream(probe, node, setpoint)
    assert mode.wait_for(last_is('recovery'), WAIT_S)
    [result] = set_parameters(probe, node, accept_setpoints=False)
    assert result.successful, result.reason
    assert mode.wait_for(last_is('nominal'), WAIT_S)
    # The setpoints keep coming; the nominal controller (goal: the start) flies regardless.
    state = subscribe_thruster_state(probe, node)
    assert state.wait_for(lambda msgs: len(msgs) >= 20 and all(
        not np.allclose(m.position, setpoint) for m in msgs[-20:]), WAIT_S)
    [result] = set_parameters(probe, node, accept_setpoints=True)
    assert result.successful, result.reason
    assert mode.wait_for(last_is('recovery'), WAIT_S)
    stream.stop()


def test_thruster_state_is_one_stamped_sample_per_step(vehicle, probe) -> None:
    """Names, one command (position) and one thrust (effort) each, stamped on the step grid."""
    node = vehicle(**QUIET)
    odometry = subscribe_odometry(probe, node)
    state = subscribe_thruster_state(probe, node)
    assert state.wait_for_count(50, WAIT_S) and odometry.wait_for_count(50, WAIT_S)
    msgs = state.snapshot()
    for msg in msgs:
        assert list(msg.name) == list(VEHICLE.thruster_names)
        assert len(msg.position) == N and len(msg.effort) == N and not msg.velocity
    stamps = [stamp_ns(m) for m in msgs]
    assert all(s > 0 and s % STEP_NS == 0 for s in stamps)
    assert stamps == sorted(set(stamps))
    # The odometry of the same step carries the same sim time.
    assert set(stamps) & {stamp_ns(m) for m in odometry.snapshot()}


def settled(msgs, expected, count: int = 25) -> bool:
    """Return whether the last `count` thrust feedbacks are all within 5 N of `expected`."""
    recent = msgs[-count:]
    return len(recent) == count and all(
        np.all(np.abs(np.array(m.effort) - expected) < 5.0) for m in recent)


def steady_thrust(vehicle, probe, setpoint: np.ndarray) -> tuple:
    """
    Start the node on noiseless commands, stream `setpoint`, wait for its healthy thrust.

    Return (node, thruster_state inbox, the setpoint stream, the healthy thrust N).
    """
    node = vehicle(command_noise_std=0.0, thrust_noise_std=1.0, setpoint_timeout_s=30.0)
    feedback = subscribe_thruster_state(probe, node)
    stream = SetpointStream(probe, node, setpoint)
    healthy = VEHICLE.max_thrust * setpoint * np.abs(setpoint)
    assert feedback.wait_for(lambda msgs: settled(msgs, healthy), WAIT_S)
    return node, feedback, stream, healthy


def test_dead_thruster_injected_through_parameters(vehicle, probe) -> None:
    setpoint = np.array([0.5, 0.5, 0.3, 0.3, 0.3])
    node, feedback, stream, healthy = steady_thrust(vehicle, probe, setpoint)
    commands = feedback
    results = set_parameters(probe, node, fault_thruster=1, fault_type='dead')
    assert all(r.successful for r in results), [r.reason for r in results]
    dead = healthy.copy()
    dead[1] = 0.0
    assert feedback.wait_for(lambda msgs: settled(msgs, dead), WAIT_S)
    # Still commanded: the drivers get 0.5, the thruster gives nothing.
    assert np.allclose(commands.snapshot()[-1].position, setpoint)
    assert 'surge_starboard dead' in node.log()

    # Invalid settings are refused with a reason, and change nothing.
    for values, reason in [
        ({'fault_type': 'exploded'}, 'fault_type must be one of'),
        ({'fault_thruster': 7}, ''),                          # outside the integer range
        ({'fault_value': 1.5}, ''),                           # outside the float range
        ({'fault_thruster': 4, 'fault_value': 0.9, 'fault_type': 'stuck'},
         'needs fault_value (command) within sway limits'),
        ({'rate_hz': 10.0}, ''),                              # read-only
    ]:
        results = set_parameters(probe, node, atomically=True, **values)
        assert not results[0].successful, values
        assert reason in results[0].reason
    assert get_parameter(probe, node, 'fault_type') == 'dead'
    assert get_parameter(probe, node, 'fault_thruster') == 1
    assert feedback.wait_for(lambda msgs: settled(msgs, dead), WAIT_S)
    results = set_parameters(probe, node, fault_type='none', fault_thruster=-1)
    assert all(r.successful for r in results)
    assert feedback.wait_for(lambda msgs: settled(msgs, healthy), WAIT_S)
    results = set_parameters(probe, node, fault_type='dead')   # no thruster chosen
    assert not results[0].successful and 'needs fault_thruster' in results[0].reason

    # A partial fault from a later sim time: it starts then, at the efficiency asked for.
    start_s = latest_sim_s(probe, node) + 2.0
    results = set_parameters(probe, node, fault_start_time=start_s, fault_thruster=0,
                             fault_value=0.4, fault_type='partial')
    assert all(r.successful for r in results), [r.reason for r in results]
    partial = healthy.copy()
    partial[0] *= 0.4
    assert feedback.wait_for(lambda msgs: settled(msgs, partial), WAIT_S)
    match = re.search(r'true fault at sim time ([0-9.]+) s: surge_port partial', node.log())
    # The log prints centiseconds; the fault starts on the first step at or after start_s.
    assert match and start_s - 0.005 <= float(match.group(1)) <= start_s + 1e-9 * STEP_NS + 0.005
    stream.stop()


def test_fault_arrays_and_the_shorthand_break_several_thrusters(vehicle, probe) -> None:
    """The shorthand is one more fault beside the arrays; each starts at its own time."""
    setpoint = np.array([0.5, 0.5, 0.3, 0.3, 0.3])
    node, feedback, stream, healthy = steady_thrust(vehicle, probe, setpoint)
    later = latest_sim_s(probe, node) + 3.0
    [result] = set_parameters(probe, node, atomically=True, fault_thruster=0,
                              fault_type='dead', fault_thrusters=['heave_bow', '4'],
                              fault_types=['partial', 'inverted'], fault_values=[0.5, 0.0],
                              fault_start_times=[0.0, later])
    assert result.successful, result.reason
    first = healthy.copy()
    first[0] = 0.0
    first[2] *= 0.5
    assert feedback.wait_for(lambda msgs: settled(msgs, first), WAIT_S)
    both = first.copy()
    both[4] = -healthy[4]
    assert feedback.wait_for(lambda msgs: settled(msgs, both), WAIT_S)
    assert np.allclose(feedback.snapshot()[-1].position, setpoint)     # still commanded
    match = re.search(r'true fault at sim time ([0-9.]+) s: surge_port dead .* sway inverted',
                      node.log())
    assert match and abs(float(match.group(1)) - later) <= 0.005 + STEP_NS * 1e-9, node.log()
    # Emptying fault_types repairs the array faults (an empty list, whatever its type:
    # test_multi_fault_nodes.py sends ros2 param's bool[]); the shorthand's stays.
    [result] = set_parameters(probe, node, fault_types=[])
    assert result.successful, result.reason
    alone = healthy.copy()
    alone[0] = 0.0
    assert feedback.wait_for(lambda msgs: settled(msgs, alone), WAIT_S)
    stream.stop()


def latest_sim_s(probe, node: NodeProcess) -> float:
    """Return the node's sim time now, from a fresh odometry message."""
    odometry = subscribe_odometry(probe, node)
    assert odometry.wait_for_count(1, WAIT_S)
    return stamp_ns(odometry.snapshot()[-1]) * 1e-9


def test_malformed_input_is_ignored_and_the_node_keeps_running(vehicle, probe) -> None:
    from auv_fault_recovery.conversions import array_msg
    from auv_fault_recovery.conversions import goal_to_msg
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import DurabilityPolicy
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    node = vehicle(**QUIET)
    odometry = subscribe_odometry(probe, node)
    mode = subscribe_mode(probe, node)
    assert wait_for_sim_time(odometry, 0)
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    setpoints = probe.node.create_publisher(Float64MultiArray, node.topic('thruster_setpoints'),
                                            reliable)
    goals = probe.node.create_publisher(PointStamped, node.topic('goal'), latched)
    assert probe.wait_for(lambda: setpoints.get_subscription_count() > 0, WAIT_S)
    setpoints.publish(array_msg([0.5] * (N - 1)))                       # wrong length
    setpoints.publish(array_msg([0.5, float('nan')] + [0.0] * (N - 2)))   # not finite
    wrong_frame = goal_to_msg([10.0, 0.0, 0.0], Time(), frame='odom')
    goals.publish(wrong_frame)
    assert probe.wait_for(lambda: 'thruster_setpoints ignored' in node.log()
                          and 'goal ignored' in node.log(), WAIT_S), node.log()
    assert "goal frame 'odom' is unknown: send it in 'world_ned' (NED" in node.log()

    # Still running, still in nominal mode, still holding the start: nothing was applied.
    start = latest_stamp(odometry)
    assert wait_for_sim_time(odometry, start + 5 * 1_000_000_000)
    assert node.proc.poll() is None
    assert [m.data for m in mode.snapshot()] == ['nominal']
    assert np.all(odometry_state(odometry.snapshot()[-1])[:3] == 0.0)
    # A proper goal is taken: the nominal controller drives toward it.
    goals.publish(goal_to_msg([2.0, 0.0, 0.0], Time()))
    assert odometry.wait_for(lambda msgs: odometry_state(msgs[-1])[0] > 0.5, WAIT_S)


def test_nominal_controller_reaches_a_goal_parameter_with_noise(vehicle, probe) -> None:
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    node = vehicle(goal_x=3.0, goal_y=-2.0, publish_clock=True)   # default noise
    odometry = subscribe_odometry(probe, node)
    clock = probe.subscribe(node.topic('clock'), Clock,     # a mock's clock is in its namespace
                            QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT))
    assert wait_for_sim_time(odometry, 45 * 1_000_000_000, timeout=60.0)
    final = odometry_state(odometry.snapshot()[-1])
    assert np.linalg.norm(final[:3] - np.array([3.0, -2.0, 0.0])) < 0.2
    ticks = [m.clock.sec * 1_000_000_000 + m.clock.nanosec for m in clock.snapshot()]
    assert ticks and all(t % STEP_NS == 0 for t in ticks)
    assert all(a < b for a, b in zip(ticks, ticks[1:]))
    # Parameter goals and the real-time factor apply at run time.
    results = set_parameters(probe, node, goal_x=0.0, goal_y=0.0, real_time_factor=RTF / 2)
    assert all(r.successful for r in results)
    assert odometry.wait_for(lambda msgs: np.hypot(*odometry_state(msgs[-1])[:2]) < 0.5, 60.0)


@pytest.mark.parametrize('real_time_factor, use_sim_time', [
    (1.0, False),
    (50.0, False),       # SIGINT lands in the middle of a step
    (50.0, True),        # the clock source's steady-clock timers run whatever use_sim_time says
])
def test_console_script_exits_0_on_sigint(vehicle, probe, real_time_factor,
                                          use_sim_time) -> None:
    node = vehicle(params_file=REPO_ROOT / 'config' / 'mock_vehicle.yaml',
                   real_time_factor=real_time_factor, use_sim_time=use_sim_time,
                   publish_clock=True)
    odometry = subscribe_odometry(probe, node)
    assert odometry.wait_for_count(10, WAIT_S)
    assert node.stop() == 0, node.log()
    assert 'Traceback' not in node.log()
    assert probe.wait_for_node_gone(node.name, STARTUP_TIMEOUT_S)


@pytest.mark.parametrize('autopilot', [True, False])
def test_a_vehicle_that_levels_flies_its_vertical_thrusters_itself(vehicle, probe,
                                                                   autopilot) -> None:
    # The BlueROV2 Heavy (an attitude hold in its file): under a surge setpoint with its
    # verticals at 0, the mock's autopilot holds it level at every step (issue #29); without
    # the autopilot the setpoint flies as given, and 1 cm of metacentric height tips it over.
    from auv_fault_recovery.conversions import array_msg
    from auv_fault_recovery.core.model import load_vehicle_config
    from std_msgs.msg import Float64MultiArray
    heavy = load_vehicle_config(REPO_ROOT / 'config' / 'bluerov2_heavy.yaml')
    node = vehicle(vehicle_config=str(REPO_ROOT / 'config' / 'bluerov2_heavy.yaml'),
                   vertical_autopilot=autopilot, **QUIET)
    odometry = subscribe_odometry(probe, node)
    commands = subscribe_thruster_state(probe, node)
    setpoint = np.array([-0.5, -0.5, 0.5, 0.5, 0.0, 0.0, 0.0, 0.0])     # forward
    publisher = probe.node.create_publisher(Float64MultiArray, node.topic('thruster_setpoints'),
                                            10)
    msg = array_msg(setpoint, heavy.thruster_names)
    timer = probe.node.create_timer(0.01, lambda: publisher.publish(msg))
    try:
        assert commands.wait_for(lambda msgs: bool(msgs) and np.allclose(
            msgs[-1].position[:4], setpoint[:4]), WAIT_S)
        start = latest_stamp(odometry)
        assert wait_for_sim_time(odometry, start + 5 * 1_000_000_000)
    finally:
        timer.cancel()
        probe.node.destroy_timer(timer)
    states = [odometry_state(m) for m in odometry.snapshot() if stamp_ns(m) >= start]
    tilt = max(float(np.degrees(np.abs(dynamics.quaternion_to_euler(s[3:7])[:2]).max()))
               for s in states)
    vertical = np.array([m.position[4:] for m in commands.snapshot()[-100:]])
    if autopilot:
        assert tilt < 20.0 and np.abs(vertical).max() > 0.05, (tilt, vertical[-1])
    else:
        assert tilt > 45.0 and not np.any(vertical), (tilt, vertical[-1])
