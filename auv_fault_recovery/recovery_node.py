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
Recovery node: the ROS adapter of the recovery executive (core/recovery/executive.py).

Everything the recovery decides (hold, plan, execute, the replan triggers, fault refinements,
done and failed) lives in the ROS-free RecoveryExecutive; this node only declares the
parameters (core/recovery/recovery_parameters.py), turns messages into executive events under one
lock, runs each plan request the executive makes in a worker thread (so the executor keeps
serving parameters, odometry and diagnostics while a search runs), publishes the command of
every control tick, the status, the plan, its setpoints as a trajectory_msgs/JointTrajectory and
its predicted path, the recovery state on /diagnostics, and measures the node clock's rate
against the wall (the executive scales its wall-clock lead by it).

A managed node (node_lifecycle.ManagedNode): configure compiles the rollout kernels (_prepare,
the warm-up), so the node is inactive only once they are ready and active after; with the
default autostart, node_main does both before the node spins. Only while active does it plan
and command: thruster_setpoints, recovery/plan, recovery/path and recovery/trajectory are
managed publishers. While not active it takes odometry and goals as ever, and remembers the
last fault set without acting on it; activate plans for that fault set (with a hold, as for a
new fault), deactivate cancels a running search and stops commanding, zero thrust the last
command (the executive is told all healthy; the fault set is kept for the next activation).
recovery/status and /diagnostics go on in every state: the status carries `lifecycle_state`,
and while not active its reason says so (and the faults are those remembered); the diagnostic
status is then WARN.

Besides the executive's parameters (core/recovery/recovery_parameters.py) the node declares its
frames (world_frame, NED; world_enu_frame, its ENU twin, in which a goal is converted) and
refuses an NMPC strategy when CasADi is not installed (it is optional: no rosdep key).
"""

import contextlib
import math
import threading
import time
from typing import Any

from auv_fault_recovery import conversions
from auv_fault_recovery.core.control import StrategyKind
from auv_fault_recovery.core.model import default_vehicle_config_path, dynamics, FaultState, \
    load_vehicle_config
from auv_fault_recovery.core.planning import install_records, load_plan_library, plan_recovery
from auv_fault_recovery.core.recovery import ActivePlan, check_parameters, choose_strategy, \
    coerce_value, ExecutiveSettings, LogEvent, LogLevel, Mode, nmpc_installed, PARAMETERS, \
    PlanAdopted, PlanRequest, RecoveryExecutive, run_request, StatusChanged, StrategyChoice
from auv_fault_recovery.core.sim import CompiledStep, RolloutSetup
from auv_fault_recovery.node_lifecycle import ManagedNode
from auv_fault_recovery.node_main import spin_node
from auv_fault_recovery.node_support import ClockCheck, hardware_prefix, subscribe_goals
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, PoseStamped
from nav_msgs.msg import Odometry, Path
import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, \
    SetParametersResult
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS_PERIOD_S = 1.0   # node clock; and at every change of mode
# The recovery's mode on /diagnostics: flying on a fault is a warning, failing an error.
MODE_LEVELS = {Mode.IDLE: DiagnosticStatus.OK, Mode.WAITING: DiagnosticStatus.WARN,
               Mode.PLANNING: DiagnosticStatus.WARN, Mode.EXECUTING: DiagnosticStatus.WARN,
               Mode.DONE: DiagnosticStatus.OK, Mode.FAILED: DiagnosticStatus.ERROR}
# The node's own parameters, beside the executive's PARAMETERS: (default, description).
FRAME_PARAMETERS = {
    'world_frame': (conversions.WORLD_FRAME, 'NED world frame: the odometry pose frame it '
                    'takes, the frame of recovery/path, and a goal frame taken as is'),
    'world_enu_frame': (conversions.WORLD_ENU_FRAME, 'ENU twin of world_frame (same origin, '
                        'east-north-up): a goal in it is converted to NED'),
}
COMMANDS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
CLOCK_WINDOW_S = 3.0     # wall seconds of (wall, node clock) samples for the clock rate
# Plausibility bounds of the inputs (finite but absurd values are rejected like malformed
# ones: a goal 1e308 m away once kept the planner busy for a minute, test_fuzz_nodes.py).
MAX_COORDINATE_M = 1e4        # the mock vehicle's goal bound
MAX_SPEED = 10.0              # m/s; the Girona 500's top speed is 0.7 m/s
MAX_RATE = 10.0               # rad/s


def _descriptor(name: str, default: Any, description: str, bounds, read_only: bool):
    descriptor = ParameterDescriptor(name=name, description=description, read_only=read_only)
    if bounds is not None and isinstance(default, float):
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=float(bounds[0]), to_value=float(bounds[1]), step=0.0)]
    elif bounds is not None and isinstance(default, int):
        descriptor.integer_range = [IntegerRange(from_value=int(bounds[0]),
                                                 to_value=int(bounds[1]), step=1)]
    return descriptor


class RecoveryNode(ManagedNode):
    """Searches for a recovery policy after a fault and commands the remaining thrusters."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recovery_node', **kwargs)
        self._lock = threading.Lock()
        # Held around every publish: destroy_node waits for one in flight (a worker's) to end.
        self._publish_lock = threading.Lock()
        # Built from the declared values below: until then the post-set callback only records
        # the values (the declarations arrive through it too).
        self._executive: RecoveryExecutive | None = None
        self._clock_samples: list = []              # (wall, node clock) pairs
        # Callbacks first, so that the declarations below go through validation too.
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._values: dict = {}
        for name, (default, description, bounds, read_only) in PARAMETERS.items():
            self.declare_parameter(name, default,
                                   _descriptor(name, default, description, bounds, read_only))
            self._values[name] = self.get_parameter(name).value
        for name, (default, description) in FRAME_PARAMETERS.items():
            self.declare_parameter(name, default, ParameterDescriptor(
                name=name, description=description, read_only=True))
        self._world_frame = self.get_parameter('world_frame').value
        self._enu_frame = self.get_parameter('world_enu_frame').value
        conversions.check_frame_names(world_frame=self._world_frame,
                                      world_enu_frame=self._enu_frame)
        reason = _nmpc_unavailable(self._values)
        if reason is not None:
            raise ValueError(reason)
        path = self._values['vehicle_config'] or str(default_vehicle_config_path())
        self._vehicle = load_vehicle_config(path)
        self._n = self._vehicle.thruster_count
        # realtime: an NMPC strategy solves in a worker thread, off the executor.
        self._executive = RecoveryExecutive(
            self._vehicle, ExecutiveSettings.from_values(self._values),
            library_size=self._values['plan_library_size'], clock_rate=self.clock_rate,
            realtime=True)
        if self._values['plan_library_file']:
            self._load_plan_library(self._values['plan_library_file'])
        self._last_status_wall = 0.0
        self._closing = threading.Event()           # set by destroy_node: workers go quiet
        self._clock_check = ClockCheck(self, 'odometry')
        # The last fault set received, in any state: the executive gets it only while active.
        self._faults_seen = FaultState.healthy(self._n)
        # Fixed names: a worker may publish while the node is being destroyed (then silently).
        self._diagnostic_name = f'{self.get_fully_qualified_name()}: recovery'
        self._hardware_id = f'{hardware_prefix(self.get_namespace())}{self._vehicle.name}'

        # Managed: silent unless active, whichever thread publishes.
        self._setpoints_pub = self.create_lifecycle_publisher(
            Float64MultiArray, 'thruster_setpoints', COMMANDS)
        self._plan_pub = self.create_lifecycle_publisher(String, 'recovery/plan', LATCHED)
        self._path_pub = self.create_lifecycle_publisher(Path, 'recovery/path', LATCHED)
        self._trajectory_pub = self.create_lifecycle_publisher(
            JointTrajectory, 'recovery/trajectory', LATCHED)
        # In every state: they say which one it is.
        self._status_pub = self.create_publisher(String, 'recovery/status', LATCHED)
        # Absolute, as diagnostic_updater's: the statuses carry the node's full name.
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(Odometry, 'odometry', self._on_odometry,
                                 qos_profile_sensor_data)
        self.create_subscription(Float64MultiArray, 'thruster_faults', self._on_faults, LATCHED)
        subscribe_goals(self, self._on_goal)     # any reliable publisher
        self.create_timer(1.0 / self._values['control_rate_hz'], self._control_step)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._publish_diagnostics)
        self._publish_status(force=True)
        self.get_logger().info(f'recovery_node ready: {self._vehicle.name}, thrusters '
                               f'{", ".join(self._vehicle.thruster_names)}')

    def _load_plan_library(self, path: str) -> None:
        """Install a campaign's plans for warm starts; a bad file is reported, not fatal."""
        try:
            records = load_plan_library(path, self._vehicle.name)
        except ValueError as error:
            self.get_logger().error(f'plan_library_file not loaded: {error}')
            return
        added = install_records(self._executive.library, records, self._n)
        self.get_logger().info(f'plan library {path}: {added} of {len(records)} plans loaded')

    # Parameters -------------------------------------------------------------------------
    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        if len(self._values) < len(PARAMETERS):
            return SetParametersResult(successful=True)   # declaration: defaults are valid
        values = dict(self._values)
        for parameter in parameters:
            if parameter.name not in PARAMETERS:
                continue
            try:
                values[parameter.name] = coerce_value(parameter.name, parameter.value)
            except ValueError as error:
                return SetParametersResult(successful=False, reason=str(error))
        reason = check_parameters(values) or _nmpc_unavailable(values)
        return SetParametersResult(successful=reason is None, reason=reason or '')

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        # Taken by the next planning run: a running search keeps the snapshot it started with.
        for parameter in parameters:
            if parameter.name in PARAMETERS:
                self._values[parameter.name] = coerce_value(parameter.name, parameter.value)
        if self._executive is not None:
            with self._lock:
                self._executive.on_settings(ExecutiveSettings.from_values(self._values))

    # Inputs -----------------------------------------------------------------------------
    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_odometry(self, msg: Odometry) -> None:
        try:
            position, quaternion, velocity = conversions.odometry_to_pose_velocity(
                msg, self._world_frame)
        except ValueError as error:
            self.get_logger().error(f'ignoring odometry: {error}', throttle_duration_sec=2.0)
            return
        if np.any(np.abs(position) > MAX_COORDINATE_M) or \
                np.any(np.abs(velocity[:3]) > MAX_SPEED) or \
                np.any(np.abs(velocity[3:]) > MAX_RATE):
            self.get_logger().error('ignoring odometry: position, velocity or rate out of the '
                                    'plausible range', throttle_duration_sec=2.0)
            return
        state = np.concatenate([position, quaternion, velocity, np.zeros(self._n)])
        now, wall = self._now_s(), time.monotonic()
        if not self._clock_check.warned:
            with contextlib.suppress(ValueError):       # an invalid stamp: no clock to compare
                self._clock_check(conversions.stamp_seconds(msg.header.stamp), now)
        with self._lock:
            self._clock_samples.append((wall, now))
            while len(self._clock_samples) > 2 and \
                    self._clock_samples[0][0] < wall - CLOCK_WINDOW_S:
                self._clock_samples.pop(0)
            self._executive.on_odometry(now, state)
        self._drain()

    def _on_goal(self, msg: PointStamped) -> None:
        try:
            goal = conversions.goal_from_msg(msg, self._world_frame, self._enu_frame)
        except ValueError as error:
            self.get_logger().error(f'ignoring goal: {error}', throttle_duration_sec=2.0)
            return
        if np.any(np.abs(goal) > MAX_COORDINATE_M):
            self.get_logger().error(f'ignoring goal: beyond {MAX_COORDINATE_M:g} m',
                                    throttle_duration_sec=2.0)
            return
        with self._lock:
            self._executive.on_goal(self._now_s(), goal)
        self._drain()

    def _on_faults(self, msg: Float64MultiArray) -> None:
        try:
            faults = conversions.fault_state_from_msg(msg, self._n)
        except ValueError as error:
            self.get_logger().error(f'ignoring thruster_faults: {error}',
                                    throttle_duration_sec=2.0)
            return
        changed = faults != self._faults_seen
        self._faults_seen = faults
        if not self.active:
            if changed:         # remembered for the activation; the status shows it
                self.get_logger().warn(
                    f'fault set {self._fault_kinds(faults) or "all healthy"} received while '
                    f'{self.lifecycle_state}: planned for once the node is activated')
                self._publish_status(force=True)
            return
        with self._lock:
            self._executive.on_faults(self._now_s(), faults)
        self._drain()

    def _fault_kinds(self, faults: FaultState) -> dict:
        return {self._vehicle.thruster_names[i]: faults.kind(i) for i in range(self._n)
                if faults.kind(i) != 'healthy'}

    # Lifecycle --------------------------------------------------------------------------
    def _prepare(self) -> None:
        """Configure: compile the rollout kernels (warm_up's work), then the node is ready."""
        self.get_logger().info('compiling the rollout kernels (tens of seconds on a cold numba '
                               'cache)')
        self._report_state()        # 'warming up' on recovery/status until ready
        start = time.monotonic()
        self._compile_kernels()
        self.get_logger().info(f'rollout kernels ready in {time.monotonic() - start:.1f} s')

    def _start_outputs(self) -> None:
        """Activate: plan for the fault set remembered while not active (the control tick runs)."""
        if self._faults_seen.is_healthy:
            return
        with self._lock:
            self._executive.on_faults(self._now_s(), self._faults_seen)
        self._drain()

    def _stop_outputs(self) -> None:
        """
        Deactivate: cancel a running search and stop commanding; the fault set stays remembered.

        The executive is told all healthy (it cancels the job and goes idle); what it says about
        that (a fault set 'changed' to healthy) is not true of the vehicle, so it is dropped.
        The last command is zero thrust, as nav2's controller server publishes a zero velocity
        when it is deactivated: the vehicle would fly the last setpoint until its timeout.
        """
        with self._lock:
            if self._executive.faults.is_healthy:
                return          # idle: it commanded nothing
            self._executive.on_faults(self._now_s(), FaultState.healthy(self._n))
            self._executive.take_events()
            self._executive.take_requests()
        self._publish(self._setpoints_pub,
                      conversions.array_msg(np.zeros(self._n), self._vehicle.thruster_names))
        self.get_logger().info('deactivated: the search is cancelled and zero thrust commanded, '
                               'then nothing; the fault set '
                               f'{self._fault_kinds(self._faults_seen)} is planned for again on '
                               'activation')

    def _report_state(self) -> None:
        self._publish_status(force=True)

    def _status_payload(self, payload: dict) -> dict:
        """Return the executive's status with the lifecycle state (and, not active, why idle)."""
        state = self.lifecycle_state
        payload['lifecycle_state'] = state
        # Issue #29: a fault must never wait for a compilation; the node says it is not ready.
        payload['warming_up'] = state == 'configuring'
        if state == 'configuring':
            payload['reason'] = (f'warming up: compiling or loading the rollout kernels for '
                                 f'{self._vehicle.name} ({self._n} thrusters); not commanding')
        elif state != 'active':
            faults = self._faults_seen
            payload['faults'] = [faults.kind(i) for i in range(self._n)]
            kinds = self._fault_kinds(faults)
            payload['reason'] = f'node {state}: not commanding' + (
                f'; fault set {kinds} to plan for once active' if kinds else '')
        return payload

    # Executive outputs ------------------------------------------------------------------
    def clock_rate(self) -> float:
        """Return node-clock seconds per wall second over the last seconds (1 if unknown)."""
        samples = self._clock_samples
        if len(samples) < 2 or samples[-1][0] - samples[0][0] < 0.2:
            return 1.0
        rate = (samples[-1][1] - samples[0][1]) / (samples[-1][0] - samples[0][0])
        return rate if rate > 0.0 else 1.0

    def _drain(self) -> None:
        """Start the requested computations and publish and log what the executive did."""
        with self._lock:
            requests = self._executive.take_requests()
            events = self._executive.take_events()
        status = False
        for event in events:
            if isinstance(event, LogEvent):
                self._log(event.level, event.text)
            elif isinstance(event, StatusChanged):
                status = True
            elif isinstance(event, PlanAdopted):
                self._publish_plan(event.active)
        if status:      # before the workers start: their first seconds hold the GIL
            self._publish_status(force=True)
        for request in requests:
            threading.Thread(target=self._plan_worker, args=(request,), daemon=True,
                             name=f'recovery_{request.kind}_{request.job}').start()

    def _log(self, level: LogLevel, text: str) -> None:
        # One call site per severity: rclpy's logger refuses a site that changes severity.
        if level == LogLevel.ERROR:
            self.get_logger().error(text)
        elif level == LogLevel.WARN:
            self.get_logger().warn(text)
        else:
            self.get_logger().info(text)

    def _plan_worker(self, request: PlanRequest) -> None:
        def progress(report) -> None:
            if self._closing.is_set():
                return
            with self._lock:
                self._executive.on_progress(request.job, report)
            self._publish_status()

        plan, failure = run_request(self._executive, request, self._now_s(), progress)
        if self._closing.is_set():
            return          # the node is going: nothing is left to publish on
        if failure:
            self.get_logger().error(f'{request.kind} failed: {failure}')
        with self._lock:
            self._executive.on_plan_result(self._now_s(), request, plan, failure)
        self._drain()

    def _control_step(self) -> None:
        if not self.active:
            return
        now = self._now_s()
        with self._lock:
            command = self._executive.tick(now)
        self._drain()
        if command is None:
            return
        self._publish(self._setpoints_pub,
                      conversions.array_msg(command, self._vehicle.thruster_names))
        self._publish_status()

    def _publish_status(self, force: bool = False) -> None:
        wall = time.monotonic()
        with self._lock:
            if not force and wall - self._last_status_wall < 1.0 / self._values[
                    'status_rate_hz']:
                return
            self._last_status_wall = wall
            payload = self._status_payload(self._executive.status(self._now_s()))
        self._publish(self._status_pub, conversions.json_msg(payload))
        if force:
            self._publish_diagnostics(payload)

    def _publish_diagnostics(self, payload: dict | None = None) -> None:
        """Publish the recovery state on /diagnostics: one status, its key-values."""
        if self._closing.is_set():
            return
        if payload is None:
            with self._lock:
                payload = self._status_payload(self._executive.status(self._now_s()))
        status = DiagnosticStatus(name=self._diagnostic_name, hardware_id=self._hardware_id)
        mode = Mode(payload['state'])
        reason = payload.get('reason') or ''
        # Not active: no recovery for a fault, whatever the mode says.
        status.level = MODE_LEVELS[mode] if payload['lifecycle_state'] == 'active' else \
            DiagnosticStatus.WARN
        status.message = f'{mode}: {reason}' if reason else str(mode)
        distance = payload['distance_to_goal_m']
        # strategy: what flies, labelled as in recovery/plan; 'none' before the first plan.
        strategy = payload.get('strategy_label') or (
            f'policy {payload["selected_rank"]}' if 'selected_rank' in payload else 'none')
        values = {'mode': str(mode), 'strategy': strategy,
                  'distance_to_goal_m': 'nan' if math.isnan(distance) else f'{distance:.3f}',
                  'reason': reason,
                  'faults': ','.join(payload['faults']),
                  'replans': str(payload['replans']),
                  'lifecycle_state': payload['lifecycle_state']}
        status.values = [KeyValue(key=key, value=str(value)) for key, value in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._publish(self._diagnostics_pub, array)

    def _publish_plan(self, active: ActivePlan) -> None:
        plan, start_s = active.plan, active.start_s
        setup = plan.setup
        payload = {'start_time_s': start_s, 'dt_s': setup.dt, 'horizon_s': setup.horizon,
                   'fourier_order': setup.basis_order, 'target': list(setup.target),
                   'thrusters': list(self._vehicle.thruster_names),
                   'driven': list(setup.driven), 'start_state': list(setup.start),
                   'current_ned': list(setup.current),
                   'basis_horizon_s': setup.basis.horizon, 'basis_offset_s': setup.basis_offset,
                   'kind': active.kind, 'strategy': self._values['strategy'],
                   'setpoints': plan.setpoints.tolist(), **plan.summary()}
        self._publish(self._plan_pub, conversions.json_msg(payload))
        self._publish(self._trajectory_pub, self.trajectory(active))
        path = Path()
        path.header.frame_id = self._world_frame
        path.header.stamp = self.get_clock().now().to_msg()
        for k, state in enumerate(plan.predicted_states):
            pose = PoseStamped()
            pose.header.frame_id = self._world_frame
            stamp_ns = int((start_s + k * setup.dt) * 1e9)
            pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(stamp_ns, 10 ** 9)
            position = state[dynamics.STATE_POSITION]
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (
                float(v) for v in position)
            q = state[dynamics.STATE_QUATERNION]
            pose.pose.orientation.w, pose.pose.orientation.x, pose.pose.orientation.y, \
                pose.pose.orientation.z = (float(v) for v in q)
            path.poses.append(pose)
        self._publish(self._path_pub, path)

    def trajectory(self, active: ActivePlan) -> JointTrajectory:
        """
        Return the plan's setpoints as a JointTrajectory, stamped with its start (node clock).

        Open loop: the driven thrusters, the command of every plan step exactly as the control
        tick sends it (the others carry the safe hold's, from the odometry). Feedback: every
        thruster, the commands the law gives along the noiseless prediction (what flies comes
        from the odometry).
        """
        plan, setup = active.plan, active.plan.setup
        names = self._vehicle.thruster_names
        if plan.strategy == StrategyKind.OPEN_LOOP:
            driven = list(setup.driven)
            names = [names[j] for j in driven]
            # Step by step as ActivePlan.command evaluates them, so the values are the same.
            positions = np.array([plan.driven_commands(k * setup.dt)
                                  for k in range(setup.steps)])
        else:
            positions = plan.setpoints
        stamp_ns = max(0, int(round(active.start_s * 1e9)))
        stamp = Time(sec=stamp_ns // 10 ** 9, nanosec=stamp_ns % 10 ** 9)
        return conversions.trajectory_msg(names, positions, setup.dt, stamp)

    def warm_up(self) -> bool:
        """
        Bring the node up in process: configure (compile the kernels) and activate it.

        For nodes made in process (tests, benchmarks), which node_main does not start; whatever
        autostart says. Return True once active.
        """
        return self.bring_up()

    def _compile_kernels(self) -> None:
        """
        Compile (or load from numba's cache) every rollout kernel now, in the main thread.

        A tiny recovery computation runs all of them: the open-loop kernel (search, seed,
        refinement, noisy runs) and the feedback kernel (re-allocation, tracking), and the
        current estimator's compiled model step (compiled_step). Not on the
        first fault: that would add the compile time to the recovery, and a kernel first
        compiled in a worker thread raced LLVM's global state (an LLVM assertion, seen once).
        """
        start = np.concatenate([[0.0, 0.0, 1.0, 1.0, 0, 0, 0], np.zeros(6 + self._n)])
        setup = RolloutSetup(self._vehicle, FaultState.with_dead(self._n, [0]), tuple(start),
                             (0.5, 0.0), horizon=1.0)
        settings = ExecutiveSettings.from_values({
            **self._values, 'max_generations': 2, 'noise_runs': 2, 'n_top': 1,
            'strategy': StrategyChoice.AUTO, 'portfolio_mpc': False})
        choose_strategy(plan_recovery(setup, settings.planner), settings)
        CompiledStep(self._vehicle, setup.faults).step(np.array(start), np.zeros(self._n), 0.1)

    def _publish(self, publisher: Publisher, msg: object) -> None:
        # A worker may finish while the node is being destroyed: from then on it is silent.
        # So may it just after a stop signal, whose handler (rclpy's, in its own thread) shuts
        # the context down before destroy_node: RCLError 'publisher's context is invalid' in
        # the worker (bench_shutdown, a plan finished as SIGTERM came, issue #32).
        with self._publish_lock:
            if self._closing.is_set() or not self.context.ok():
                return
            try:
                publisher.publish(msg)
            except Exception:  # noqa: B902 - RCLError, only once the context is shut down
                if self.context.ok():
                    raise

    def destroy_node(self) -> None:
        """Cancel a running search before the node goes."""
        self._closing.set()
        with self._publish_lock:
            pass            # a publish already started has ended
        with self._lock:
            self._executive.on_faults(self._now_s(), FaultState.healthy(self._n))
            self._executive.take_events()
        super().destroy_node()


def _nmpc_unavailable(values: dict) -> str | None:
    """Return why an NMPC strategy cannot be flown here (CasADi missing), or None."""
    wants = values['strategy'] == StrategyChoice.MPC or values['portfolio_mpc']
    if wants and not nmpc_installed():
        return ('the NMPC peer (strategy mpc, portfolio_mpc) needs CasADi, which is not '
                'installed: pip install casadi (no rosdep key; optional, see package.xml)')
    return None


def main(args: list[str] | None = None) -> None:
    """Run the node until SIGINT or an external shutdown, then shut down in order."""
    spin_node(RecoveryNode, args)


if __name__ == '__main__':
    main()
