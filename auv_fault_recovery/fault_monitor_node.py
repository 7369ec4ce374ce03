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
Fault monitor node: isolates thruster faults from commanded against measured thrust.

Subscribes `thruster_state` (sensor_msgs/JointState, conversions.thruster_state_from_msg: name
the thrusters, position the normalised commands applied over the step, effort the measured
thrust, N, header.stamp the time of the sample; best effort, a bounded queue). Each sample feeds
the ROS-free core.fault_detection.FaultDetector at its stamp (its docstring has the method), so
a burst after an executor lag is timed as it was taken; duplicated and out-of-order stamps are
dropped, gaps restart the prediction (counted, throttled warnings). A stamp more than max_gap_s
ahead of the node clock (when it runs) is dropped as a stamp from the future; stamps more than
node_support.CLOCK_DISAGREEMENT_S from the node clock either way are warned about once (a wrong
use_sim_time, or a /clock that is another vehicle's).

The detector's tuning is one parameter per DetectorConfig field, range-checked as it is set (a
bad value is refused with DetectorConfig's reason) and applied to the running detector.
thrust_feedback_noise_std (N) defaults to -1: the vehicle file's thrust_feedback_noise_std,
else 1 N; the value in use and where it came from are logged at start and on every change.

Publishes `thruster_faults` (conversions.fault_state_to_msg: n x 3 rows of efficiency,
stuck_command (NaN: not stuck), inverted (0/1); reliable + transient local, depth 1) at start,
all healthy, and on every change; `/diagnostics` (diagnostic_msgs/DiagnosticArray, one status
per thruster named `<fully qualified node name>: thruster <name>`, hardware id
`[<namespace>/]<vehicle>/<thruster>`, so that the vehicles of a fleet stay apart on the one
/diagnostics topic diagnostic_updater and the aggregator use) every diagnostics_period_s of the
node clock:
ERROR with the fault kind for an isolated fault; WARN 'not verified' for a thruster that gave no
evidence (barely commanded and silent, or no samples at all) for more than
verification_timeout_s, with the time since; OK 'healthy' otherwise. Malformed messages get a
throttled error and are dropped.

A managed node (node_lifecycle.ManagedNode; with the default autostart, active as it starts).
It monitors only while active: samples that arrive in any other state are not fed to the
detector (the first after an activation restarts its prediction, as after any gap), and
`thruster_faults` is a managed publisher, published (the faults known so far) at every
activation and on every change while active. /diagnostics goes on in every state: while not
active each thruster's status is STALE 'not monitored: <lifecycle state>', with the key
lifecycle_state; the verification timeout counts from the activation.
"""

from dataclasses import fields
import math

from auv_fault_recovery import conversions
from auv_fault_recovery.core.estimation import CONFIG_RANGES, DetectorConfig, FaultDetector
from auv_fault_recovery.core.model import default_vehicle_config_path, describe_faults, \
    load_vehicle_config
from auv_fault_recovery.node_lifecycle import ManagedNode
from auv_fault_recovery.node_main import spin_node
from auv_fault_recovery.node_support import ClockCheck, hardware_prefix
from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Best effort like the publisher's sensor-data QoS, but 2 s of 50 Hz samples deep (sensor data
# keeps 5): a burst after an executor lag is kept and timed by its stamps, and the queue stays
# bounded whatever arrives.
THRUSTER_STATE_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT,
                                durability=DurabilityPolicy.VOLATILE)
LOG_THROTTLE_S = 1.0
DETECTOR_PARAMETERS = tuple(f.name for f in fields(DetectorConfig))
VERIFICATION_TIMEOUT_RANGE = (0.1, 3600.0)


class FaultMonitorNode(ManagedNode):
    """Detects and isolates thruster faults; publishes them and per-thruster diagnostics."""

    def __init__(self, **kwargs) -> None:
        super().__init__('fault_monitor_node', **kwargs)
        self._ready = False
        self._detector: FaultDetector | None = None
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self.declare_parameter('vehicle_config', '', ParameterDescriptor(
            description='Vehicle model YAML (empty: the bundled config/girona500.yaml)',
            read_only=True))
        path = self.get_parameter('vehicle_config').value or default_vehicle_config_path()
        self.vehicle = load_vehicle_config(path)
        self._names = self.vehicle.thruster_names
        defaults = DetectorConfig()
        for name in DETECTOR_PARAMETERS:
            low, high, description = CONFIG_RANGES[name]
            self.declare_parameter(name, getattr(defaults, name), ParameterDescriptor(
                description=description, floating_point_range=[
                    FloatingPointRange(from_value=low, to_value=high, step=0.0)]))
        self.declare_parameter('diagnostics_period_s', 1.0, ParameterDescriptor(
            description='Period of the /diagnostics array, s of the node clock',
            read_only=True, floating_point_range=[
                FloatingPointRange(from_value=0.01, to_value=60.0, step=0.0)]))
        low, high = VERIFICATION_TIMEOUT_RANGE
        self.declare_parameter('verification_timeout_s', 5.0, ParameterDescriptor(
            description='A healthy thruster that gave no evidence (below the guard, or no '
            'samples) for longer than this is reported not verified (WARN), s',
            floating_point_range=[FloatingPointRange(from_value=low, to_value=high, step=0.0)]))
        self._verification_timeout_s = self.get_parameter('verification_timeout_s').value

        self._detector = FaultDetector(self.vehicle, self._config_from({}))
        self._last_sample_time = 0.0
        self._last_arrival_s: float | None = None      # node clock of the last valid sample
        self._started_s: float | None = None           # node clock of the first diagnostics
        self._dropped = 0                               # duplicates + out of order, logged
        self._check_clock = ClockCheck(self, 'thruster_state')

        # Managed: the faults only while monitoring (published at every activation).
        self._faults_pub = self.create_lifecycle_publisher(Float64MultiArray, 'thruster_faults',
                                                           LATCHED_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(JointState, 'thruster_state', self._on_thruster_state,
                                 THRUSTER_STATE_QOS)
        self.create_timer(self.get_parameter('diagnostics_period_s').value,
                          self._publish_diagnostics)
        self._ready = True
        self.get_logger().info(
            f'watching {self.vehicle.thruster_count} thrusters {list(self._names)} of '
            f'{self.vehicle.name!r}: {self._detector.config}; {self._noise_in_use()}')

    # Parameters ---------------------------------------------------------------------------

    def _config_from(self, pending: dict) -> DetectorConfig:
        """Return the detector config of the current parameters overlaid with `pending`."""
        values = {}
        for name in DETECTOR_PARAMETERS:
            if name in pending:
                values[name] = pending[name]
            elif self.has_parameter(name):
                values[name] = self.get_parameter(name).value
        return DetectorConfig(**values)

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Reject a detector setting DetectorConfig refuses, or a bad timeout, with the reason."""
        for p in parameters:
            if p.name == 'verification_timeout_s':
                low, high = VERIFICATION_TIMEOUT_RANGE
                if not isinstance(p.value, float) or not low <= p.value <= high:
                    return SetParametersResult(successful=False, reason=(
                        f'verification_timeout_s must be a float in [{low:g}, {high:g}] s, got '
                        f'{p.value!r}'))
        pending = {p.name: p.value for p in parameters if p.name in DETECTOR_PARAMETERS}
        if not pending:
            return SetParametersResult(successful=True)
        try:
            self._config_from(pending)
        except (ValueError, TypeError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        """Hand a changed tuning to the detector (faults found so far are kept)."""
        names = {p.name for p in parameters}
        if 'verification_timeout_s' in names:
            self._verification_timeout_s = self.get_parameter('verification_timeout_s').value
        if not self._ready or not names & set(DETECTOR_PARAMETERS):
            return
        self._detector.config = self._config_from({})
        self.get_logger().info(f'detector tuning now {self._detector.config}; '
                               f'{self._noise_in_use()}')

    def _noise_in_use(self) -> str:
        std, source = self._detector.feedback_noise
        where = {'parameter': 'thrust_feedback_noise_std', 'vehicle': 'the vehicle file',
                 'default': 'the default: neither the parameter nor the vehicle file sets it'}
        return f'thrust-feedback noise {std:g} N ({where[source]})'

    # Input --------------------------------------------------------------------------------

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # Each problem logs from its own call site: rclpy throttles per call site.

    def _on_thruster_state(self, msg: JointState) -> None:
        if not self.active:
            return          # not monitoring (the subscription stays: no rematching)
        try:
            stamp, command, thrust = conversions.thruster_state_from_msg(msg, self._names)
            now = self._now_s()
            self._check_clock(stamp, now)
            max_gap = self._detector.config.max_gap_s
            if now > 0.0 and stamp > now + max_gap:
                raise ValueError(f'stamp {stamp:.3f} s is more than max_gap_s {max_gap:g} s '
                                 f'ahead of the clock ({now:.3f} s)')
            restarts = self._detector.restarts
            changed = self._detector.update(stamp, command, thrust)
        except ValueError as error:
            self.get_logger().error(f'thruster_state: message ignored: {error}',
                                    throttle_duration_sec=LOG_THROTTLE_S)
            return
        if self._detector.time == stamp:
            self._last_arrival_s = now
        if self._detector.restarts != restarts:
            self.get_logger().warn(
                f'samples {stamp - self._last_sample_time:.3f} s apart at {stamp:.2f} s '
                f'(max_gap_s {max_gap:g}): prediction restarted, no evidence for '
                'settle_time_s', throttle_duration_sec=LOG_THROTTLE_S)
        dropped = self._detector.duplicates + self._detector.out_of_order
        if dropped != self._dropped:
            self._dropped = dropped
            self.get_logger().warn(
                f'thruster_state: dropped {self._detector.duplicates} duplicated and '
                f'{self._detector.out_of_order} out-of-order samples so far',
                throttle_duration_sec=LOG_THROTTLE_S)
        if self._detector.time == stamp:
            self._last_sample_time = stamp
        if changed:
            faults = self._detector.faults
            self.get_logger().warn(f'thruster faults at {stamp:.2f} s: '
                                   f'{describe_faults(faults, self._names)}')
            self._publish_faults()

    # Lifecycle ----------------------------------------------------------------------------

    def _start_outputs(self) -> None:
        """Activate: the faults known so far; the verification timeout counts from now."""
        self._started_s = None
        self._last_arrival_s = None
        self._publish_faults()

    # Output -------------------------------------------------------------------------------

    def _publish_faults(self) -> None:
        self._faults_pub.publish(
            conversions.fault_state_to_msg(self._detector.faults, self._names))

    def _publish_diagnostics(self) -> None:
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        if not self.active:
            self._publish_not_monitored(array)
            return
        # No samples at all is no evidence either, on the node clock (stamps may use another).
        now = self._now_s()
        if self._started_s is None:
            self._started_s = now    # the first tick of the node clock (sim time: once it runs)
        silent_s = now - (self._started_s if self._last_arrival_s is None
                          else self._last_arrival_s)
        timeout = self._verification_timeout_s
        for d in self._detector.diagnostics():
            status = DiagnosticStatus()
            status.name = self._status_name(d.name)
            since = silent_s if math.isnan(d.since_evidence_s) else d.since_evidence_s + silent_s
            if d.kind != 'healthy':
                status.level, status.message = DiagnosticStatus.ERROR, d.kind
            elif since > timeout:
                status.level = DiagnosticStatus.WARN
                status.message = f'not verified: no evidence for {since:.1f} s'
            else:
                status.level, status.message = DiagnosticStatus.OK, d.kind
            status.hardware_id = self._hardware_id(d.name)
            values = {
                'detector_state': d.state,
                'residual': d.residual, 'threshold': d.threshold, 'expected_thrust': d.expected,
                'measured_thrust': d.measured, 'guard_active': d.guard_active,
                'evidence_s': d.evidence_s, 'efficiency': d.efficiency,
                'stuck_command': d.stuck_command, 'inverted': d.inverted,
                'estimated_kind': d.estimated_kind, 'estimated_value': d.estimated_value,
                'since_evidence_s': since,
            }
            status.values = [KeyValue(key=key, value=self._format(value))
                             for key, value in values.items()]
            array.status.append(status)
        self._diagnostics_pub.publish(array)

    def _hardware_id(self, thruster: str) -> str:
        return f'{hardware_prefix(self.get_namespace())}{self.vehicle.name}/{thruster}'

    def _publish_not_monitored(self, array: DiagnosticArray) -> None:
        """Publish one STALE status per thruster: not monitored in this lifecycle state."""
        state = self.lifecycle_state
        for name in self._names:
            array.status.append(DiagnosticStatus(
                level=DiagnosticStatus.STALE, name=self._status_name(name),
                message=f'not monitored: {state}', hardware_id=self._hardware_id(name),
                values=[KeyValue(key='lifecycle_state', value=state)]))
        self._diagnostics_pub.publish(array)

    def _status_name(self, thruster: str) -> str:
        return f'{self.get_fully_qualified_name()}: thruster {thruster}'

    @staticmethod
    def _format(value) -> str:
        if isinstance(value, bool):
            return 'true' if value else 'false'
        if isinstance(value, float):
            return 'nan' if math.isnan(value) else f'{value:.4f}'
        return str(value)


def main(args: list[str] | None = None) -> None:
    """Run the node until SIGINT or an external shutdown, then shut down in order."""
    spin_node(FaultMonitorNode, args)


if __name__ == '__main__':
    main()
