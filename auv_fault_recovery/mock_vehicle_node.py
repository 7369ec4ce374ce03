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
Mock vehicle node: stands in for the Girona 500, its thrusters and its normal controller.

Every tick of a wall-time (steady clock) timer advances the core 6-DOF model (the truth) by one
step of 1 / rate_hz sim seconds; the timer period is (1 / rate_hz) / real_time_factor, so the
node is the clock source of the system (it publishes `clock` when publish_clock is true: /clock at
the root namespace, <namespace>/clock under one, so that each vehicle keeps its own clock; its
own timers never wait on sim time). One tick, in order:
  1. the command: the nominal controller (core.nominal_control, all thrusters, toward the goal)
     until the first valid message on `thruster_setpoints`; from then on the last setpoint, or
     zeros once it is older than setpoint_timeout_s (sim time): `control_mode` says which
     ('nominal', 'recovery', 'stopped'). A vehicle with an attitude hold (vertical_autopilot)
     flies its vertical group on the hold law at every step instead (rollout.hold_commands,
     healthy, at the depth where the setpoints took over), as ArduSub levels a BlueROV2 in its
     own fast loop: through the topic at 20 Hz with its latency the 1 cm metacentric height
     rolled +-40 deg in the demo at 4x real time (issue #29). Setting accept_setpoints false
     hands control back to the nominal controller (setpoints then ignored) until set true;
  2. each injected fault becomes active once the sim time reaches its start time (any number
     of faults, any times: fault_injection.py says how the shorthand fault_thruster /
     fault_type / fault_value / fault_start_time and the parallel arrays fault_thrusters /
     fault_types / fault_values / fault_start_times make the list);
  3. Gaussian command noise (command_noise_std) is added, then core.rollout.simulate_step
     saturates, applies the faults, the rotor lag and the dynamics (with the model-mismatch
     scales and the current);
  4. publishes `clock`, `odometry` (with sensor noise) and `thruster_state`, one
     sensor_msgs/JointState per step stamped with the step's sim time (conversions.
     thruster_state_msg): position the noisy commands after saturation, before faults, effort
     the thrust of each rotor, faults applied, with sensor noise (N). One stamped message, so
     the fault monitor pairs a command with its thrust and times them as they were taken.
The true faults are logged, never published: the fault monitor has to find them. A fault setting
that cannot be injected (arrays of different lengths, an unknown kind or thruster, a value out of
range, a thruster failing twice) is refused with the reason and changes nothing; an empty or an
integer array given for a string or double one (what `ros2 param set` makes of `[]` and
`[0, 4]`) is taken as meant (_coerce_arrays).

QoS: `odometry` and `thruster_state` are reliable, volatile, keep last 10, which serves reliable
subscribers (RViz's default) and best-effort ones (sensor data) alike; a `goal` is taken from
any reliable publisher, volatile or transient local (node_support.subscribe_goals).
A goal comes in the NED world frame (world_frame) or its ENU twin (world_enu_frame, converted).

A managed node (node_lifecycle.ManagedNode; with the default autostart, active as it starts).
The simulation runs only while active: the step timer runs from each activation to the next
deactivation, and `clock`, `odometry`, `thruster_state` and `control_mode` are managed
publishers. Not active, the vehicle is paused where it was, its sim time stopped; it still takes
parameters, goals and setpoints (a setpoint's age is sim time, which does not pass). Each
activation publishes the sim time on `clock` and the control mode (latched), then the steps go
on from where they stopped.
"""

from enum import StrEnum
import math

from auv_fault_recovery import conversions, fault_injection
from auv_fault_recovery.core.control import NominalController
from auv_fault_recovery.core.model import default_vehicle_config_path, dynamics, FaultState, \
    load_vehicle_config, perturbed_vehicle, VehicleConfig
from auv_fault_recovery.core.sim import rollout
from auv_fault_recovery.node_lifecycle import ManagedNode
from auv_fault_recovery.node_main import spin_node
from auv_fault_recovery.node_support import subscribe_goals
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Odometry
import numpy as np
from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import String

FAULT_TYPES = fault_injection.FAULT_TYPES
# The fault arrays' types: declared statically typed, empty by default.
FAULT_ARRAYS = {'fault_thrusters': Parameter.Type.STRING_ARRAY,
                'fault_types': Parameter.Type.STRING_ARRAY,
                'fault_values': Parameter.Type.DOUBLE_ARRAY,
                'fault_start_times': Parameter.Type.DOUBLE_ARRAY}
ARRAY_TYPES = (Parameter.Type.BYTE_ARRAY, Parameter.Type.BOOL_ARRAY, Parameter.Type.INTEGER_ARRAY,
               Parameter.Type.DOUBLE_ARRAY, Parameter.Type.STRING_ARRAY)


class ControlMode(StrEnum):
    """Who commands the mock's thrusters (published on `control_mode`)."""

    NOMINAL = 'nominal'         # its own nominal controller, to the goal
    RECOVERY = 'recovery'       # the recovery node's setpoints, while they are fresh
    STOPPED = 'stopped'         # zeros: the setpoints went stale (setpoint_timeout_s)


LOG_THROTTLE_S = 1.0
RATE_CHECK_PERIOD_S = 5.0
GOAL_LIMIT_M = 1e4          # the range of goal_x/y/z; a goal of 1e300 m would overflow to NaN

SETPOINT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
# Reliable, keep last 10: a reliable subscriber (RViz's default) gets it as well as a best-effort
# one (sensor data); keep-last, so a slow subscriber never blocks the simulation.
STATE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Reliable, keep last 1: serves the best-effort /clock subscription of rclpy's TimeSource
# (and rclcpp's ClockQoS) as well as reliable subscribers.
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)

NOISE_PARAMETERS = ('position_noise_std', 'orientation_noise_std', 'linear_velocity_noise_std',
                    'angular_velocity_noise_std', 'thrust_noise_std', 'command_noise_std')


def _float_range(low: float, high: float) -> list:
    return [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]


def _stamp(nanoseconds: int) -> Time:
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def truth_model(vehicle: VehicleConfig, damping_scale: float,
                thrust_scale: float) -> VehicleConfig:
    """Return the vehicle simulated: its damping and thrust scaled (perturbed_vehicle)."""
    return perturbed_vehicle(vehicle, damping_scale=damping_scale, thrust_scale=thrust_scale)


class MockVehicleNode(ManagedNode):
    """Simulated vehicle: takes thruster commands, applies injected faults, publishes its state."""

    def __init__(self, **kwargs) -> None:
        super().__init__('mock_vehicle_node', **kwargs)
        self._ready = False
        self.add_pre_set_parameters_callback(self._coerce_arrays)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._declare('vehicle_config', str(default_vehicle_config_path()),
                      'Vehicle model YAML (empty: the bundled config/girona500.yaml)',
                      read_only=True)
        path = self.get_parameter('vehicle_config').value or default_vehicle_config_path()
        self.vehicle = load_vehicle_config(path)
        n = self.vehicle.thruster_count
        self._declare_parameters(n)
        self._world_frame = self.get_parameter('world_frame').value
        self._enu_frame = self.get_parameter('world_enu_frame').value
        self._body_frame = self.get_parameter('body_frame').value
        conversions.check_frame_names(world_frame=self._world_frame,
                                      world_enu_frame=self._enu_frame,
                                      body_frame=self._body_frame)

        rate_hz = self.get_parameter('rate_hz').value
        self._step_ns = int(round(1e9 / rate_hz))
        self._dt = self._step_ns * 1e-9
        self._steps = 0
        self._rng = np.random.default_rng(self.get_parameter('seed').value)
        self._state = rollout.initial_state(
            self.vehicle,
            position=[self.get_parameter(f'initial_{a}').value for a in 'xyz'],
            euler=(0.0, 0.0, self.get_parameter('initial_yaw').value))
        self._measured = self._state.copy()
        self._goal = np.array([self.get_parameter(f'goal_{a}').value for a in 'xyz'])
        self._controller = NominalController(self.vehicle)
        self._healthy = FaultState.healthy(n)
        self._faults = self._healthy
        self._fault_events: list = []           # [(start ns, the fault set from then on)]
        self._setpoint: np.ndarray | None = None
        self._setpoint_ns = 0
        self._hold_depth = 0.0
        self._vertical = np.isin(np.arange(n), self.vehicle.indices_in_group('vertical'))
        self._mode = ControlMode.NOMINAL                # published at the activation
        self._apply_all()

        if self.get_parameter('use_sim_time').value:
            self.get_logger().warn('use_sim_time is true, but this node is the clock source: '
                                   'its timers run on the steady clock and stamps on its '
                                   'own sim time')
        # Managed, all of them: nothing leaves a paused vehicle.
        self._odometry_pub = self.create_lifecycle_publisher(Odometry, 'odometry', STATE_QOS)
        self._thruster_state_pub = self.create_lifecycle_publisher(JointState, 'thruster_state',
                                                                   STATE_QOS)
        self._mode_pub = self.create_lifecycle_publisher(String, 'control_mode', LATCHED_QOS)
        # Relative: /clock at the root namespace, <namespace>/clock under one (one clock per
        # vehicle; two mocks on one /clock made every monitor drop stamps, issue #31).
        self._clock_pub = self.create_lifecycle_publisher(ClockMsg, 'clock', CLOCK_QOS) \
            if self.get_parameter('publish_clock').value else None
        self.create_subscription(Float64MultiArray, 'thruster_setpoints', self._on_setpoints,
                                 SETPOINT_QOS)
        subscribe_goals(self, self._on_goal)     # any reliable publisher

        self._wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._rate_check_ns = self._wall_clock.now().nanoseconds
        self._rate_check_steps = 0
        self._timer = self.create_timer(self._timer_period_s(), self._tick,
                                        clock=self._wall_clock)
        self._timer.cancel()        # runs while active (_start_outputs)
        self._ready = True
        self.get_logger().info(
            f'mock vehicle {self.vehicle.name!r}: {n} thrusters {self.vehicle.thruster_names}, '
            f'{rate_hz:g} Hz sim steps at {self.get_parameter("real_time_factor").value:g}x '
            f'real time, goal {self._goal.tolist()}')

    # Parameters ---------------------------------------------------------------------------

    def _declare(self, name: str, default, description: str, read_only: bool = False,
                 float_range: tuple | None = None, integer_range: tuple | None = None) -> None:
        descriptor = ParameterDescriptor(description=description, read_only=read_only)
        if float_range is not None:
            descriptor.floating_point_range = _float_range(*float_range)
        if integer_range is not None:
            descriptor.integer_range = [IntegerRange(
                from_value=integer_range[0], to_value=integer_range[1], step=1)]
        self.declare_parameter(name, default, descriptor)

    def _declare_parameters(self, n: int) -> None:
        d = self._declare
        d('rate_hz', 50.0, 'Sim steps per sim second (step = 1 / rate_hz)', read_only=True,
          float_range=(1.0, 1000.0))
        d('real_time_factor', 1.0, 'Sim seconds per wall second (timer period = '
          '(1 / rate_hz) / real_time_factor)', float_range=(0.01, 1000.0))
        d('publish_clock', True, 'Publish the sim time on `clock` (rosgraph_msgs/Clock): /clock '
          'at the root namespace, <namespace>/clock under one (remap the /clock of the nodes on '
          "this vehicle's sim time to it)", read_only=True)
        d('seed', 0, 'Seed of the command and sensor noise', read_only=True,
          integer_range=(0, 2 ** 31 - 1))
        for axis in 'xyz':
            d(f'initial_{axis}', 0.0, f'Initial {axis} position, m, world NED', read_only=True,
              float_range=(-1e4, 1e4))
        d('initial_yaw', 0.0, 'Initial heading, rad (0 = north)', read_only=True,
          float_range=(-math.pi, math.pi))
        for axis in 'xyz':
            d(f'goal_{axis}', self.get_parameter(f'initial_{axis}').value,
              f'Goal {axis} of the nominal controller, m, world NED (default: the initial '
              'position); a `goal` message replaces it',
              float_range=(-GOAL_LIMIT_M, GOAL_LIMIT_M))
        d('world_frame', conversions.WORLD_FRAME, 'NED world frame: odometry pose frame, and a '
          'goal frame taken as is', read_only=True)
        d('world_enu_frame', conversions.WORLD_ENU_FRAME, 'ENU twin of world_frame (same '
          'origin, east-north-up): a goal in it is converted to NED', read_only=True)
        d('body_frame', conversions.BODY_FRAME, 'FRD body frame: the odometry child frame',
          read_only=True)
        d('setpoint_timeout_s', 0.5, 'Sim seconds after the last thruster_setpoints message '
          'at which the commands drop to zero', float_range=(0.01, 60.0))
        d('vertical_autopilot', True, 'A vehicle with an attitude hold flies its verticals on '
          'the hold law at every step (depth where setpoints took over, level), as its '
          'autopilot would, ignoring their setpoints; false: setpoints fly every thruster')
        d('accept_setpoints', True, 'Follow thruster_setpoints once they arrive; false: the '
          'nominal controller flies and setpoints are ignored (hands control back, e.g. once a '
          'fault is repaired)')
        d('command_noise_std', 0.02, 'Std of the Gaussian noise added to each normalised '
          'command before saturation', float_range=(0.0, 0.5))
        d('position_noise_std', 0.01, 'Odometry position noise std, m', float_range=(0.0, 10.0))
        d('orientation_noise_std', 0.002, 'Odometry roll/pitch/yaw noise std, rad',
          float_range=(0.0, 1.0))
        d('linear_velocity_noise_std', 0.005, 'Odometry linear velocity noise std, m/s',
          float_range=(0.0, 1.0))
        d('angular_velocity_noise_std', 0.002, 'Odometry angular velocity noise std, rad/s',
          float_range=(0.0, 1.0))
        d('thrust_noise_std', -1.0, 'Noise std of the measured thrust (thruster_state effort), '
          "N; negative: the vehicle file's thrust_feedback_noise_std, else 1 N",
          float_range=(-1.0, 100.0))
        d('fault_thruster', -1, f'Index of the thruster to break, 0..{n - 1} '
          f'{self.vehicle.thruster_names}; -1 = none. The single-fault shorthand: one more '
          'fault beside the arrays (fault_thrusters ...), on another thruster',
          integer_range=(-1, n - 1))
        d('fault_value', 0.0, 'Efficiency in [0, 1] for partial, command for stuck',
          float_range=(-1.0, 1.0))
        d('fault_start_time', 0.0, 'Sim time, s, from which the fault is active (0: as soon '
          'as set); also the start of the array faults when fault_start_times is empty',
          float_range=(0.0, fault_injection.START_LIMIT_S))
        d('fault_type', 'none', f'Injected fault: one of {FAULT_TYPES}; set it last')
        self._declare_array('fault_thrusters', 'Faults, any number, as parallel arrays: the '
                            'thruster of each, by name or index (e.g. [surge_port, sway] or '
                            '[0, 4]); one entry per entry of fault_types')
        self._declare_array('fault_values', 'Value of each array fault: efficiency in [0, 1] '
                            'for partial, command for stuck, ignored for dead and inverted; '
                            'one per fault, or empty (all 0)')
        self._declare_array('fault_start_times', 'Sim time, s, from which each array fault '
                            'is active; one per fault, or empty (all at fault_start_time)')
        self._declare_array('fault_types', f'Kind of each array fault, one of '
                            f'{fault_injection.KINDS}; empty: no array fault. Set it last (or '
                            'all the arrays at once): its length is the number of faults, and '
                            'a set the arrays do not agree on is refused with the reason')
        d('damping_scale', 1.0, 'Model mismatch: factor on the true linear and quadratic '
          'damping', float_range=(0.1, 10.0))
        d('thrust_scale', 1.0, "Model mismatch: factor on every thruster's true max thrust",
          float_range=(0.1, 10.0))
        d('current_north', 0.0, 'Constant water current, north component, m/s',
          float_range=(-3.0, 3.0))
        d('current_east', 0.0, 'Constant water current, east component, m/s',
          float_range=(-3.0, 3.0))

    def _declare_array(self, name: str, description: str) -> None:
        """Declare a fault array, statically typed and empty unless overridden."""
        # rclpy infers byte[] from an empty default: declare the type, then set the empty value.
        self.declare_parameter(name, FAULT_ARRAYS[name], ParameterDescriptor(
            description=description))
        if self.get_parameter_or(name).type_ == Parameter.Type.NOT_SET:
            self.set_parameters([Parameter(name, FAULT_ARRAYS[name], [])])

    def _value(self, name: str, pending: dict):
        if name in pending:
            return pending[name]
        return self.get_parameter_or(name).value       # None: not declared (or set) yet

    def _coerce_arrays(self, parameters: list[Parameter]) -> list[Parameter]:
        """
        Take an empty array of any type, or integers for doubles or strings, as meant.

        `ros2 param set` sends `[]` as an empty bool[], `[0, 4]` as an int[] and `[1]` too: the
        fault arrays' declared types would refuse them for their type alone.
        """
        coerced = []
        for parameter in parameters:
            wanted = FAULT_ARRAYS.get(parameter.name)
            if wanted is not None and parameter.type_ != wanted and \
                    parameter.type_ in ARRAY_TYPES:
                values = list(parameter.value)
                if not values:
                    parameter = Parameter(parameter.name, wanted, [])
                elif parameter.type_ == Parameter.Type.INTEGER_ARRAY:
                    convert = str if wanted == Parameter.Type.STRING_ARRAY else float
                    parameter = Parameter(parameter.name, wanted, [convert(v) for v in values])
            coerced.append(parameter)
        return coerced

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Reject fault settings that do not make sense together, with the reason."""
        pending = {p.name: p.value for p in parameters}
        if not set(fault_injection.PARAMETERS) & set(pending):
            return SetParametersResult(successful=True)
        try:
            self._fault_list(lambda name: self._value(name, pending))
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _fault_list(self, value) -> list:
        """Return the InjectedFaults the fault parameters (value(name)) ask for; ValueError."""
        return fault_injection.fault_list(
            {name: value(name) for name in fault_injection.PARAMETERS},
            self.vehicle.thruster_names, (self.vehicle.command_min, self.vehicle.command_max))

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        """Apply changed parameters (after construction; the constructor applies them all)."""
        if not self._ready:
            return
        names = {p.name for p in parameters}
        self._apply_all(names)
        if 'real_time_factor' in names:
            self._timer.timer_period_ns = int(round(self._timer_period_s() * 1e9))
            self._restart_rate_check()
        if names & {'goal_x', 'goal_y', 'goal_z'}:
            self._goal = np.array([self.get_parameter(f'goal_{a}').value for a in 'xyz'])
            self._controller.reset()
            self.get_logger().info(f'goal set by parameter: {self._goal.tolist()}')

    def _apply_all(self, names: set | None = None) -> None:
        def changed(*keys: str) -> bool:
            return names is None or bool(names & set(keys))

        get = self.get_parameter
        if changed('damping_scale', 'thrust_scale'):
            self._truth = truth_model(self.vehicle, get('damping_scale').value,
                                      get('thrust_scale').value)
        if changed('current_north', 'current_east'):
            current = np.array([get('current_north').value, get('current_east').value, 0.0])
            self._current = current if np.any(current) else None
        if changed(*NOISE_PARAMETERS):
            self._noise = {name: get(name).value for name in NOISE_PARAMETERS}
            stated = self.vehicle.thrust_feedback_noise_std     # what the fault monitor reads
            if self._noise['thrust_noise_std'] < 0.0:
                self._noise['thrust_noise_std'] = 1.0 if stated is None else stated
            self._covariances = tuple(
                np.diag(np.repeat([self._noise[a] ** 2, self._noise[b] ** 2], 3)).ravel()
                for a, b in (('position_noise_std', 'orientation_noise_std'),
                             ('linear_velocity_noise_std', 'angular_velocity_noise_std')))
        if changed('setpoint_timeout_s'):
            self._timeout_ns = int(round(get('setpoint_timeout_s').value * 1e9))
        if changed('vertical_autopilot'):
            self._autopilot = bool(get('vertical_autopilot').value) and \
                self.vehicle.attitude_hold.active
        if changed('accept_setpoints'):
            self._accept_setpoints = get('accept_setpoints').value
            if not self._accept_setpoints and self._setpoint is not None:
                self._setpoint = None
                self._controller.reset()
        if changed(*fault_injection.PARAMETERS):
            faults = self._fault_list(lambda name: get(name).value)
            self._fault_events = [
                (int(round(start * 1e9)), state)
                for start, state in fault_injection.fault_events(faults,
                                                                 self.vehicle.thruster_count)]
            if names is not None:
                self.get_logger().info('fault request: ' + fault_injection.describe(
                    faults, self.vehicle.thruster_names) + ' (sim time)')

    def _timer_period_s(self) -> float:
        return self._dt / self.get_parameter('real_time_factor').value

    def _describe(self, faults: FaultState) -> str:
        broken = [f'{self.vehicle.thruster_names[i]} {faults.kind(i)} (efficiency '
                  f'{faults.efficiency[i]:g}, stuck {faults.stuck_command[i]}, inverted '
                  f'{faults.inverted[i]})'
                  for i in range(faults.thruster_count) if faults.kind(i) != 'healthy']
        return ', '.join(broken) if broken else 'no fault'

    # Inputs -------------------------------------------------------------------------------

    def _on_setpoints(self, msg: Float64MultiArray) -> None:
        if not self._accept_setpoints:
            return
        try:
            setpoint = conversions.array_from_msg(msg, self.vehicle.thruster_count)
        except ValueError as error:
            self.get_logger().error(f'thruster_setpoints ignored: {error}',
                                    throttle_duration_sec=LOG_THROTTLE_S)
            return
        self._setpoint = setpoint
        self._setpoint_ns = self._steps * self._step_ns

    def _on_goal(self, msg: PointStamped) -> None:
        try:
            goal = conversions.goal_from_msg(msg, self._world_frame, self._enu_frame)
            if np.any(np.abs(goal) > GOAL_LIMIT_M):
                raise ValueError(f'goal {goal.tolist()} outside +-{GOAL_LIMIT_M:g} m (the range '
                                 'of the goal parameters)')
        except ValueError as error:
            self.get_logger().error(f'goal ignored: {error}',
                                    throttle_duration_sec=LOG_THROTTLE_S)
            return
        if not np.array_equal(goal, self._goal):
            self._goal = goal
            self._controller.reset()
            self.get_logger().info(f'goal from topic: {goal.tolist()}')

    # Lifecycle ----------------------------------------------------------------------------

    def _start_outputs(self) -> None:
        """Activate: the sim time and the control mode, then the steps go on."""
        if self._clock_pub is not None:
            self._clock_pub.publish(ClockMsg(clock=_stamp(self._steps * self._step_ns)))
        self._mode_pub.publish(String(data=str(self._mode)))
        self.get_logger().info(f'control mode: {self._mode}')
        self._restart_rate_check()      # the pause is no missed real-time factor
        self._timer.reset()

    def _stop_outputs(self) -> None:
        """Deactivate: pause the simulation (no step, so nothing is published)."""
        self._timer.cancel()
        self.get_logger().info(f'simulation paused at sim time '
                               f'{self._steps * self._step_ns * 1e-9:.2f} s')

    # Simulation ---------------------------------------------------------------------------

    def _set_mode(self, mode: ControlMode) -> None:
        if mode != self._mode:
            self._mode = mode
            self._mode_pub.publish(String(data=str(mode)))
            self.get_logger().info(f'control mode: {mode}')

    def _command(self, now_ns: int) -> np.ndarray:
        if self._setpoint is None:
            self._set_mode(ControlMode.NOMINAL)
            return self._controller.command(self._measured, self._goal)
        if self._mode == ControlMode.NOMINAL:
            self._hold_depth = float(self._measured[2])     # where the setpoints took over
        if now_ns - self._setpoint_ns <= self._timeout_ns:
            self._set_mode(ControlMode.RECOVERY)
            return self._autopilot_verticals(self._setpoint)
        if self._mode != ControlMode.STOPPED:
            self.get_logger().warn(
                f'no thruster_setpoints for {(now_ns - self._setpoint_ns) * 1e-9:.2f} s (sim): '
                f'commanding zero thrust{" but the vertical hold" if self._autopilot else ""}')
        self._set_mode(ControlMode.STOPPED)
        return self._autopilot_verticals(np.zeros(self.vehicle.thruster_count))

    def _autopilot_verticals(self, command: np.ndarray) -> np.ndarray:
        """Return the command, the verticals on the hold law with vertical_autopilot."""
        if not self._autopilot:
            return command
        held = rollout.hold_commands(self.vehicle, self._healthy, self._measured, self._hold_depth)
        return np.where(self._vertical, held, command)

    def _update_faults(self, now_ns: int) -> None:
        active = self._healthy
        for start_ns, faults in self._fault_events:     # in time order, each the whole set
            if now_ns < start_ns:
                break
            active = faults
        if active != self._faults:
            self._faults = active
            self.get_logger().warn(f'true fault at sim time {now_ns * 1e-9:.2f} s: '
                                   f'{self._describe(active)} (not published)')

    def _gaussian(self, name: str, size: int) -> np.ndarray | None:
        std = self._noise[name]
        return self._rng.normal(0.0, std, size) if std > 0.0 else None

    def _measure(self, state: np.ndarray) -> np.ndarray:
        measured = state.copy()
        noise = self._gaussian('position_noise_std', 3)
        if noise is not None:
            measured[dynamics.STATE_POSITION] += noise
        noise = self._gaussian('orientation_noise_std', 3)
        if noise is not None:
            euler = dynamics.quaternion_to_euler(state[dynamics.STATE_QUATERNION]) + noise
            measured[dynamics.STATE_QUATERNION] = dynamics.euler_to_quaternion(*euler)
        noise = self._gaussian('linear_velocity_noise_std', 3)
        if noise is not None:
            measured[dynamics.STATE_LINEAR_VELOCITY] += noise
        noise = self._gaussian('angular_velocity_noise_std', 3)
        if noise is not None:
            measured[dynamics.STATE_ANGULAR_VELOCITY] += noise
        return measured

    def _odometry(self, stamp: Time) -> Odometry:
        msg = conversions.state_to_odometry(self._measured, stamp,
                                            world_frame=self._world_frame,
                                            body_frame=self._body_frame)
        msg.pose.covariance, msg.twist.covariance = self._covariances
        return msg

    def _tick(self) -> None:
        try:
            self._step()
        except Exception:  # noqa: B902 - re-raised unless SIGINT shut the context down mid-tick
            if self.context.ok():
                raise

    def _step(self) -> None:
        """Advance the simulation by one step and publish what the vehicle's sensors see."""
        n = self.vehicle.thruster_count
        now_ns = self._steps * self._step_ns
        command = self._command(now_ns)
        self._update_faults(now_ns)
        noise = self._gaussian('command_noise_std', n)
        if noise is not None:
            command = command + noise
        sent = np.clip(command, self.vehicle.command_min, self.vehicle.command_max)
        self._state = rollout.simulate_step(self._truth, self._faults, self._state, command,
                                            self._dt, self._current)
        self._steps += 1
        stamp = _stamp(self._steps * self._step_ns)
        rotors = self._state[dynamics.STATE_ROTOR_OFFSET:]
        thrust = rollout.thruster_forces(self._truth, self._faults, rotors)
        noise = self._gaussian('thrust_noise_std', n)
        if noise is not None:
            thrust = thrust + noise
        self._measured = self._measure(self._state)

        if self._clock_pub is not None:
            self._clock_pub.publish(ClockMsg(clock=stamp))
        self._odometry_pub.publish(self._odometry(stamp))
        self._thruster_state_pub.publish(conversions.thruster_state_msg(
            stamp, self.vehicle.thruster_names, sent, thrust))
        self._check_rate()

    def _restart_rate_check(self) -> None:
        self._rate_check_ns = self._wall_clock.now().nanoseconds
        self._rate_check_steps = self._steps

    def _check_rate(self) -> None:
        wall_ns = self._wall_clock.now().nanoseconds - self._rate_check_ns
        if wall_ns < RATE_CHECK_PERIOD_S * 1e9:
            return
        achieved = (self._steps - self._rate_check_steps) * self._step_ns / wall_ns
        wanted = self.get_parameter('real_time_factor').value
        if achieved < 0.9 * wanted:
            self.get_logger().warn(f'real_time_factor {wanted:g} not reached: {achieved:.2f} '
                                   f'over the last {wall_ns * 1e-9:.1f} s',
                                   throttle_duration_sec=30.0)
        self._restart_rate_check()


def main(args: list[str] | None = None) -> None:
    """Run the node until SIGINT or an external shutdown, then shut down in order."""
    spin_node(MockVehicleNode, args)


if __name__ == '__main__':
    main()
