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

Subscribes `thruster_commands` (normalised commands after saturation) and `thruster_feedback`
(measured thrust, N), both std_msgs/Float64MultiArray in the vehicle's thruster order, sensor-data
QoS. The messages carry no stamp: each feedback message is paired with the latest command and
timed by the node clock at its arrival (sim time with use_sim_time), the order in which
mock_vehicle_node publishes them every step (commands, then feedback). The pairs feed the
ROS-free core.fault_detection.FaultDetector (its docstring has the method).

Publishes `thruster_faults` (conversions.fault_state_to_msg: n x 3 rows of efficiency,
stuck_command (NaN: not stuck), inverted (0/1); reliable + transient local, depth 1) at start,
all healthy, and on every change; `/diagnostics` (diagnostic_msgs/DiagnosticArray, one status
per thruster named `<node name>: thruster <name>`, OK or ERROR, message the fault kind) every
diagnostics_period_s of the node clock. Malformed messages get a throttled error and are dropped.
"""

from dataclasses import fields
import math

from auv_fault_recovery import conversions
from auv_fault_recovery.core.fault_detection import CONFIG_RANGES
from auv_fault_recovery.core.fault_detection import DetectorConfig
from auv_fault_recovery.core.fault_detection import FaultDetector
from auv_fault_recovery.core.faults import describe_faults
from auv_fault_recovery.core.vehicle import default_vehicle_config_path
from auv_fault_recovery.core.vehicle import load_vehicle_config
from auv_fault_recovery.node_main import spin_node
from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from diagnostic_msgs.msg import KeyValue
import numpy as np
from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import qos_profile_sensor_data
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
LOG_THROTTLE_S = 1.0
DETECTOR_PARAMETERS = tuple(f.name for f in fields(DetectorConfig))


class FaultMonitorNode(Node):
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

        self._detector = FaultDetector(self.vehicle, self._config_from({}))
        self._command: np.ndarray | None = None
        self._command_time: float | None = None
        self._last_sample_time = 0.0

        self._faults_pub = self.create_publisher(Float64MultiArray, 'thruster_faults',
                                                 LATCHED_QOS)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(Float64MultiArray, 'thruster_commands', self._on_commands,
                                 qos_profile_sensor_data)
        self.create_subscription(Float64MultiArray, 'thruster_feedback', self._on_feedback,
                                 qos_profile_sensor_data)
        self._publish_faults()
        self.create_timer(self.get_parameter('diagnostics_period_s').value,
                          self._publish_diagnostics)
        self._ready = True
        self.get_logger().info(
            f'watching {self.vehicle.thruster_count} thrusters {list(self._names)} of '
            f'{self.vehicle.name!r}: {self._detector.config}')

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
        """Reject a detector setting DetectorConfig refuses, with its reason."""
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
        if not self._ready or not {p.name for p in parameters} & set(DETECTOR_PARAMETERS):
            return
        self._detector.config = self._config_from({})
        self.get_logger().info(f'detector tuning now {self._detector.config}')

    # Input --------------------------------------------------------------------------------

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # Each topic logs from its own call site: rclpy throttles per call site.

    def _on_commands(self, msg: Float64MultiArray) -> None:
        try:
            command = conversions.array_from_msg(msg, self.vehicle.thruster_count)
        except ValueError as error:
            self.get_logger().error(f'thruster_commands: message ignored: {error}',
                                    throttle_duration_sec=LOG_THROTTLE_S)
            return
        self._command = command
        self._command_time = self._now_s()

    def _on_feedback(self, msg: Float64MultiArray) -> None:
        try:
            thrust = conversions.array_from_msg(msg, self.vehicle.thruster_count)
        except ValueError as error:
            self.get_logger().error(f'thruster_feedback: message ignored: {error}',
                                    throttle_duration_sec=LOG_THROTTLE_S)
            return
        now = self._now_s()
        if now == 0.0:
            self.get_logger().info('waiting for the clock (use_sim_time and no /clock yet)',
                                   throttle_duration_sec=LOG_THROTTLE_S)
            return
        if self._command is None:
            self.get_logger().warn('thruster_feedback before any thruster_commands: ignored',
                                   throttle_duration_sec=LOG_THROTTLE_S)
            return
        max_age = self._detector.config.max_gap_s
        if now - self._command_time > max_age:
            self.get_logger().warn(
                f'last thruster_commands is {now - self._command_time:.2f} s old (more than '
                f'max_gap_s {max_age:g} s): feedback ignored',
                throttle_duration_sec=LOG_THROTTLE_S)
            return
        restarts = self._detector.restarts
        changed = self._detector.update(now, self._command, thrust)
        if self._detector.restarts != restarts:
            self.get_logger().warn(
                f'samples {now - self._last_sample_time:.3f} s apart at {now:.2f} s (max_gap_s '
                f'{max_age:g}): prediction restarted, no evidence for settle_time_s',
                throttle_duration_sec=LOG_THROTTLE_S)
        self._last_sample_time = now
        if changed:
            faults = self._detector.faults
            self.get_logger().warn(f'thruster faults at {now:.2f} s: '
                                   f'{describe_faults(faults, self._names)}')
            self._publish_faults()

    # Output -------------------------------------------------------------------------------

    def _publish_faults(self) -> None:
        self._faults_pub.publish(
            conversions.fault_state_to_msg(self._detector.faults, self._names))

    def _publish_diagnostics(self) -> None:
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        for d in self._detector.diagnostics():
            status = DiagnosticStatus()
            status.level = DiagnosticStatus.OK if d.kind == 'healthy' else DiagnosticStatus.ERROR
            status.name = f'{self.get_name()}: thruster {d.name}'
            status.message = d.kind
            status.hardware_id = f'{self.vehicle.name}/{d.name}'
            values = {
                'detector_state': d.state,
                'residual': d.residual, 'threshold': d.threshold, 'expected_thrust': d.expected,
                'measured_thrust': d.measured, 'guard_active': d.guard_active,
                'evidence_s': d.evidence_s, 'efficiency': d.efficiency,
                'stuck_command': d.stuck_command, 'inverted': d.inverted,
                'estimated_kind': d.estimated_kind, 'estimated_value': d.estimated_value,
            }
            status.values = [KeyValue(key=key, value=self._format(value))
                             for key, value in values.items()]
            array.status.append(status)
        self._diagnostics_pub.publish(array)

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
