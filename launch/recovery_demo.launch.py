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

"""Start the mock vehicle, the fault monitor and the recovery node with their parameters."""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    """
    Return the three nodes, each with its own parameter file and the vehicle model.

    The vehicle model (config/girona500.yaml) is not a ROS parameter file: each node reads it
    through its read-only `vehicle_config` parameter. The mock vehicle is the clock source
    (publish_clock), so the other two run on sim time.
    """
    config = os.path.join(get_package_share_directory('auv_fault_recovery'), 'config')
    vehicle = os.path.join(config, 'girona500.yaml')

    def node(name: str, params: str, sim_time: bool) -> Node:
        return Node(
            package='auv_fault_recovery',
            executable=name,
            name=name,
            output='screen',
            parameters=[os.path.join(config, params),
                        {'vehicle_config': vehicle, 'use_sim_time': sim_time}],
        )

    return LaunchDescription([
        node('mock_vehicle_node', 'mock_vehicle.yaml', sim_time=False),
        node('fault_monitor_node', 'fault_monitor.yaml', sim_time=True),
        node('recovery_node', 'recovery.yaml', sim_time=True),
    ])
