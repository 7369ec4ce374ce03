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
The demo's observer: one rclpy node in a background executor thread, in a context of its own.

It publishes the goal, sets the mock vehicle's fault through its parameter service, reads every
node's parameters, and records odometry, thruster faults, the recovery status and plans, the
recovery path and the control mode, each with its sim time (the last odometry stamp) and wall
time; an odometry row holds the position, the body velocity and the attitude (attitude.py).
Waits are condition-based: every message and a 50 ms timer notify the waiters.
"""

import json
import math
import threading
import time

from auv_fault_recovery.demo.attitude import odometry_row


class Observer:
    """The demo's rclpy node in a background executor thread, with condition-based waits."""

    def __init__(self, thruster_count: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, qos_profile_sensor_data, QoSProfile, \
            ReliabilityPolicy
        from geometry_msgs.msg import PointStamped
        from nav_msgs.msg import Odometry, Path as PathMsg
        from std_msgs.msg import Float64MultiArray, String

        self.n = thruster_count
        self.condition = threading.Condition()
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('recovery_demo', context=self.context)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        # attitude.ODOMETRY_FIELDS: (sim s, x, y, z, u, v, roll, pitch, yaw), position NED m,
        # body velocity FRD m/s, zyx Euler angles rad
        self.odometry: list = []
        self.clock_samples: list = []   # (wall s, sim s), the last few seconds
        self.faults: list = []          # (sim s, wall s, FaultState)
        self.statuses: list = []        # (sim s, wall s, dict)
        self.plans: list = []           # (sim s, wall s, dict)
        self.path: list | None = None   # [(x, y), ...] of recovery/path
        self.modes: list = []           # (sim s, mode)
        self.sim_time = math.nan
        self._goal_pub = self.node.create_publisher(PointStamped, 'goal', latched)
        self.node.create_subscription(Odometry, 'odometry', self._on_odometry,
                                      qos_profile_sensor_data)
        self.node.create_subscription(Float64MultiArray, 'thruster_faults', self._on_faults,
                                      latched)
        self.node.create_subscription(String, 'recovery/status', self._on_status, latched)
        self.node.create_subscription(String, 'recovery/plan', self._on_plan, latched)
        self.node.create_subscription(PathMsg, 'recovery/path', self._on_path, latched)
        self.node.create_subscription(String, 'control_mode', self._on_mode, latched)
        self.node.create_timer(0.05, self._notify)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name='recovery_demo_spin',
                                        daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException
        try:
            self._executor.spin()
        except ExternalShutdownException:
            pass

    def _notify(self) -> None:
        with self.condition:
            self.condition.notify_all()

    def _on_odometry(self, msg) -> None:
        row = odometry_row(msg)
        stamp = row[0]
        wall = time.monotonic()
        with self.condition:
            self.odometry.append(row)
            self.sim_time = stamp
            self.clock_samples.append((wall, stamp))
            while len(self.clock_samples) > 2 and self.clock_samples[0][0] < wall - 5.0:
                self.clock_samples.pop(0)
            self.condition.notify_all()

    def _on_faults(self, msg) -> None:
        from auv_fault_recovery.conversions import fault_state_from_msg
        try:
            faults = fault_state_from_msg(msg, self.n)
        except ValueError as error:
            self.node.get_logger().error(f'ignoring thruster_faults: {error}',
                                         throttle_duration_sec=2.0)
            return
        with self.condition:
            self.faults.append((self.sim_time, time.monotonic(), faults))
            self.condition.notify_all()

    def _on_json(self, store: list, msg) -> None:
        try:
            payload = json.loads(msg.data)
        except ValueError as error:
            self.node.get_logger().error(f'ignoring a non-JSON message: {error}',
                                         throttle_duration_sec=2.0)
            return
        with self.condition:
            store.append((self.sim_time, time.monotonic(), payload))
            self.condition.notify_all()

    def _on_status(self, msg) -> None:
        self._on_json(self.statuses, msg)

    def _on_plan(self, msg) -> None:
        self._on_json(self.plans, msg)

    def _on_path(self, msg) -> None:
        with self.condition:
            self.path = [(p.pose.position.x, p.pose.position.y) for p in msg.poses]
            self.condition.notify_all()

    def _on_mode(self, msg) -> None:
        with self.condition:
            self.modes.append((self.sim_time, msg.data))
            self.condition.notify_all()

    def wait_for(self, predicate, timeout: float) -> bool:
        """Wait until predicate() holds (checked on every message and every 50 ms)."""
        with self.condition:
            return self.condition.wait_for(predicate, max(0.0, timeout))

    def clock_rate(self, span_s: float) -> float:
        """Return sim s per wall s over the last span_s of odometry (nan when too little)."""
        with self.condition:
            samples = [s for s in self.clock_samples if s[0] >= time.monotonic() - span_s]
        if len(samples) < 2 or samples[-1][0] - samples[0][0] < 0.8 * span_s:
            return math.nan
        return (samples[-1][1] - samples[0][1]) / (samples[-1][0] - samples[0][0])

    def wait_ready(self, name: str, deadline: float, processes: dict) -> bool:
        """Wait until a node answers get_parameters (a node process exiting ends the wait)."""
        from rcl_interfaces.srv import GetParameters
        client = self.node.create_client(GetParameters, f'/{name}/get_parameters')
        try:
            def gone() -> bool:
                return any(p.poll() is not None for p in processes.values())

            if not self.wait_for(lambda: client.service_is_ready() or gone(),
                                 deadline - time.monotonic()) or gone():
                return False
            while (remaining := deadline - time.monotonic()) > 0 and not gone():
                future = client.call_async(GetParameters.Request())
                future.add_done_callback(lambda _: self._notify())
                if self.wait_for(future.done, min(1.0, remaining)):
                    return True
                future.cancel()   # a request sent while the service was matching is lost
            return False
        finally:
            self.node.destroy_client(client)

    def get_parameters(self, name: str, names: tuple, timeout: float = 10.0) -> dict:
        """Return {parameter: value} of a node through its parameter service."""
        from rclpy.parameter import parameter_value_to_python
        from rclpy.parameter_client import AsyncParameterClient
        client = AsyncParameterClient(self.node, name)
        if not client.wait_for_services(timeout_sec=timeout):
            raise RuntimeError(f'{name}: no parameter services')
        future = client.get_parameters(list(names))
        future.add_done_callback(lambda _: self._notify())
        if not self.wait_for(future.done, timeout) or future.result() is None:
            raise RuntimeError(f'{name}: get_parameters did not answer')
        values = future.result().values
        return {k: parameter_value_to_python(v) for k, v in zip(names, values)}

    def list_parameters(self, name: str, timeout: float = 10.0) -> tuple:
        """Return the names of every parameter a node declares (`ros2 param list`)."""
        from rclpy.parameter_client import AsyncParameterClient
        client = AsyncParameterClient(self.node, name)
        if not client.wait_for_services(timeout_sec=timeout):
            raise RuntimeError(f'{name}: no parameter services')
        future = client.list_parameters()
        future.add_done_callback(lambda _: self._notify())
        if not self.wait_for(future.done, timeout) or future.result() is None:
            raise RuntimeError(f'{name}: list_parameters did not answer')
        return tuple(sorted(future.result().result.names))

    def set_parameters(self, name: str, values: dict, timeout: float = 10.0) -> tuple:
        """Set parameters atomically through the node's service; return (ok, reason)."""
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient
        client = AsyncParameterClient(self.node, name)
        if not client.wait_for_services(timeout_sec=timeout):
            return False, f'{name}: no parameter services'
        future = client.set_parameters_atomically(
            [Parameter(k, value=v) for k, v in values.items()])
        future.add_done_callback(lambda _: self._notify())
        if not self.wait_for(future.done, timeout) or future.result() is None:
            return False, f'{name}: set_parameters did not answer'
        result = future.result().result
        return bool(result.successful), result.reason

    def publish_goal(self, goal: tuple) -> None:
        """Publish the goal (latched), world NED."""
        from auv_fault_recovery.conversions import goal_to_msg
        from builtin_interfaces.msg import Time
        self._goal_pub.publish(goal_to_msg(goal, Time()))

    def snapshot(self) -> dict:
        """Return copies of everything recorded so far."""
        with self.condition:
            return {'odometry': list(self.odometry), 'faults': list(self.faults),
                    'statuses': list(self.statuses), 'plans': list(self.plans),
                    'path': None if self.path is None else list(self.path),
                    'modes': list(self.modes), 'sim_time': self.sim_time}

    def close(self) -> None:
        """Stop the executor thread and shut the context down."""
        import rclpy
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=10.0)
        self._executor.shutdown()
        self.node.destroy_node()
