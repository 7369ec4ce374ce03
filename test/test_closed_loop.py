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
The whole loop on real middleware: mock vehicle, fault monitor and recovery node (issue #5).

Nominal drive toward the goal; surge_port is killed through the mock vehicle's parameter
service; the fault is isolated on thruster_faults; a plan is published; the recovery status goes
planning -> executing -> done; the mock vehicle, with its command and sensor noise, ends within
0.2 m of the goal. Sim time at a real-time factor of 5, so the 60 s plan takes about 12 s.
"""

import json

from auv_fault_recovery import conversions
from auv_fault_recovery.core.vehicle import load_default_vehicle
from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import qos_profile_sensor_data
from std_msgs.msg import Float64MultiArray, String

from auv_fault_recovery.recovery_node import LATCHED  # noqa: I100

GOAL = (4.0, 0.0, 5.0)
SIM = ['-p', 'use_sim_time:=true']


def position(msg: Odometry) -> np.ndarray:
    return np.array([msg.pose.pose.position.x, msg.pose.pose.position.y])


def test_nominal_drive_fault_isolation_plan_and_recovery(probe, start_node) -> None:
    vehicle = load_default_vehicle()
    processes = [
        start_node('mock_vehicle_node', '-p', 'real_time_factor:=5.0', '-p', 'initial_z:=5.0'),
        start_node('fault_monitor_node', *SIM),
        start_node('recovery_node', *SIM),
    ]
    for name in ('mock_vehicle_node', 'fault_monitor_node', 'recovery_node'):
        assert probe.wait_for_node_ready(name, 60.0)
    odometry = probe.subscribe('odometry', Odometry, qos_profile_sensor_data)
    faults = probe.subscribe('thruster_faults', Float64MultiArray, LATCHED)
    status = probe.subscribe('recovery/status', String, LATCHED)
    plans = probe.subscribe('recovery/plan', String, LATCHED)
    goal = probe.node.create_publisher(conversions.PointStamped, 'goal', LATCHED)
    goal.publish(conversions.goal_to_msg(GOAL, Time()))

    # Nominal drive: the vehicle heads for the goal on its own controller.
    assert odometry.wait_for(lambda msgs: msgs and position(msgs[-1])[0] > 1.0, 60.0)
    assert all(json.loads(m.data)['state'] == 'idle' for m in status.snapshot())

    mock = AsyncParameterClient(probe.node, 'mock_vehicle_node')
    assert mock.wait_for_services(10.0)
    future = mock.set_parameters_atomically([Parameter('fault_thruster', value=0),
                                             Parameter('fault_type', value='dead')])
    assert probe.wait_for(future.done, 10.0) and future.result().result.successful
    injected = odometry.snapshot()[-1].header.stamp
    injected_s = injected.sec + injected.nanosec * 1e-9

    def isolated(msgs) -> bool:
        if not msgs:
            return False
        state = conversions.fault_state_from_msg(msgs[-1], vehicle.thruster_count)
        return [state.kind(i) for i in range(5)] == ['dead'] + ['healthy'] * 4

    assert faults.wait_for(isolated, 30.0)
    # Detection within 0.5 s of sim time: the recovery status carries the node clock.
    assert status.wait_for(lambda msgs: any(json.loads(m.data)['state'] == 'planning'
                                            for m in msgs), 30.0)
    first_planning = next(json.loads(m.data) for m in status.snapshot()
                          if json.loads(m.data)['state'] == 'planning')
    assert first_planning['time_s'] - injected_s <= 0.5 + 0.2   # + one odometry period
    assert plans.wait_for_count(1, 60.0)
    assert status.wait_for(lambda msgs: json.loads(msgs[-1].data)['state'] in ('done', 'failed'),
                           120.0)
    sequence = [json.loads(m.data)['state'] for m in status.snapshot()]
    changes = [s for i, s in enumerate(sequence) if i == 0 or s != sequence[i - 1]]
    assert changes == ['idle', 'planning', 'executing', 'done'], changes
    final = position(odometry.snapshot()[-1])
    assert np.linalg.norm(final - np.array(GOAL[:2])) <= 0.2
    assert all(p.poll() is None for p in processes)
