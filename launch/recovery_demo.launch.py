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
Start one vehicle: the mock vehicle (optional), the fault monitor and the recovery node.

The arguments are nav2 bringup's (`ros2 launch auv_fault_recovery recovery_demo.launch.py
--show-args`):

  namespace          the vehicle's namespace ('' = the root); every topic is relative but
                     /diagnostics (its statuses carry the nodes' full names), and the clock
                     follows: the mock publishes <namespace>/clock and the other two nodes have
                     /clock remapped to it, so each vehicle keeps its own clock;
  use_sim_time       the fault monitor and the recovery node on the mock's clock (true) or on
                     wall time (false: a real vehicle); the mock, the clock source, never is;
  params_file        one file for the three nodes, on top of their own (empty: none), keyed by
                     node name or `/**`;
  mock_vehicle_params_file, fault_monitor_params_file, recovery_params_file
                     each node's own file (default: the shipped config/<node>.yaml, keyed
                     `/**` so that they apply under any namespace);
  vehicle_config     the vehicle model YAML every node reads (default config/girona500.yaml);
  log_level          the nodes' log level (debug, info, warn, error, fatal);
  use_mock_vehicle   start the mock vehicle (false: a real vehicle provides odometry,
                     thruster_state and takes thruster_setpoints);
  autostart          the nodes' `autostart` (nav2 bringup's name): true, each node configures
                     and activates itself as it starts (the recovery node is active once its
                     kernels are compiled); false, they wait unconfigured for `ros2 lifecycle
                     set <node> configure` and `activate` (or a lifecycle manager's).

The three nodes are managed (lifecycle) nodes, but this file starts them as launch_ros
Nodes, not LifecycleNodes: no lifecycle manager or launch event handler drives them here, the
nodes' own autostart does. With autostart:=false a user's lifecycle manager can take over
(nav2_lifecycle_manager with bond_timeout 0: these nodes make no bond; doc/ros.md).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = 'auv_fault_recovery'
NODES = ('mock_vehicle_node', 'fault_monitor_node', 'recovery_node')
LOG_LEVELS = ('debug', 'info', 'warn', 'error', 'fatal')
TRUE, FALSE = ('true', '1', 'yes'), ('false', '0', 'no')


def _flag(context: LaunchContext, name: str) -> bool:
    value = LaunchConfiguration(name).perform(context).strip().lower()
    if value not in TRUE + FALSE:
        raise ValueError(f'launch argument {name} must be true or false, got {value!r}')
    return value in TRUE


def _clock_topic(namespace: str) -> str:
    """Return the mock vehicle's clock topic: /clock at the root, <namespace>/clock under one."""
    stripped = namespace.strip('/')
    return f'/{stripped}/clock' if stripped else '/clock'


def _nodes(context: LaunchContext) -> list:
    """Return the nodes, their arguments resolved (per-node files, one file, the clock)."""
    namespace = LaunchConfiguration('namespace').perform(context)
    shared = LaunchConfiguration('params_file').perform(context)
    vehicle = LaunchConfiguration('vehicle_config').perform(context)
    log_level = LaunchConfiguration('log_level').perform(context).strip().lower()
    if log_level not in LOG_LEVELS:
        raise ValueError(f'launch argument log_level must be one of {LOG_LEVELS}, got '
                         f'{log_level!r}')
    use_sim_time = _flag(context, 'use_sim_time')
    autostart = _flag(context, 'autostart')
    nodes = []
    for name in NODES:
        if name == 'mock_vehicle_node' and not _flag(context, 'use_mock_vehicle'):
            continue
        files = [LaunchConfiguration(f'{name.removesuffix("_node")}_params_file').perform(
            context)] + ([shared] if shared else [])
        # The mock is the clock source: its timers run on the steady clock whatever it says.
        sim_time = use_sim_time and name != 'mock_vehicle_node'
        nodes.append(Node(
            package=PACKAGE, executable=name, name=name, namespace=namespace, output='screen',
            parameters=[*files, {'vehicle_config': vehicle, 'use_sim_time': sim_time,
                                 'autostart': autostart}],
            remappings=[('/clock', _clock_topic(namespace))],
            arguments=['--ros-args', '--log-level', log_level]))
    return nodes


def generate_launch_description() -> LaunchDescription:
    """Return the arguments and the nodes of one vehicle (see the module's docstring)."""
    config = os.path.join(get_package_share_directory(PACKAGE), 'config')
    arguments = [
        DeclareLaunchArgument('namespace', default_value='',
                              description="The vehicle's namespace ('' = the root)"),
        DeclareLaunchArgument('use_sim_time', default_value='true',
                              description='Run the fault monitor and the recovery node on the '
                              "mock vehicle's clock (false: wall time, a real vehicle)"),
        DeclareLaunchArgument('params_file', default_value='',
                              description='One params file for all nodes, on top of their own '
                              '(empty: none)'),
        DeclareLaunchArgument('mock_vehicle_params_file',
                              default_value=os.path.join(config, 'mock_vehicle.yaml'),
                              description="The mock vehicle's params file"),
        DeclareLaunchArgument('fault_monitor_params_file',
                              default_value=os.path.join(config, 'fault_monitor.yaml'),
                              description="The fault monitor's params file"),
        DeclareLaunchArgument('recovery_params_file',
                              default_value=os.path.join(config, 'recovery.yaml'),
                              description="The recovery node's params file"),
        DeclareLaunchArgument('vehicle_config',
                              default_value=os.path.join(config, 'girona500.yaml'),
                              description='The vehicle model YAML every node reads'),
        DeclareLaunchArgument('log_level', default_value='info',
                              description=f'Log level of the nodes, one of {LOG_LEVELS}'),
        DeclareLaunchArgument('use_mock_vehicle', default_value='true',
                              description='Start the mock vehicle (false: a real vehicle)'),
        DeclareLaunchArgument('autostart', default_value='true',
                              description='Configure and activate the (managed) nodes as they '
                              'start (false: they wait for `ros2 lifecycle set`)'),
    ]
    return LaunchDescription([*arguments, OpaqueFunction(function=_nodes)])
