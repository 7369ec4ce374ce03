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
The nodes as a ROS user meets them (issue #31): frames, goals, params files, the launch file.

Goals from any reliable publisher (`ros2 topic pub`'s default and a latched one) reach both
nodes that take them; a goal in the ENU twin of the world frame is converted, one in an unknown
frame refused with the reason; the shipped params files are keyed `/**` and apply under a
namespace; the launch file declares nav2 bringup's arguments.
"""

import ast
import importlib.util
from pathlib import Path

from auv_fault_recovery import conversions
from auv_fault_recovery.node_support import clock_disagreement, CLOCK_DISAGREEMENT_S, \
    hardware_prefix
from builtin_interfaces.msg import Time
from node_process import get_parameter, namespace_for, NodeProcess
import numpy as np
import pytest
from repo_paths import REPO_ROOT
import yaml

STARTUP_TIMEOUT_S = 60.0    # the recovery node answers once its kernels are loaded
WAIT_S = 30.0
LAUNCH_FILE = REPO_ROOT / 'launch' / 'recovery_demo.launch.py'
LAUNCH_ARGUMENTS = {'namespace', 'use_sim_time', 'params_file', 'mock_vehicle_params_file',
                    'fault_monitor_params_file', 'recovery_params_file', 'vehicle_config',
                    'log_level', 'use_mock_vehicle', 'autostart'}
PARAMS_FILES = ('mock_vehicle.yaml', 'fault_monitor.yaml', 'recovery.yaml')


# --- Frames, without ROS processes ----------------------------------------------------------

def test_a_goal_in_the_ned_world_frame_is_taken_as_is() -> None:
    msg = conversions.goal_to_msg((3.0, -1.0, 5.0), Time())
    np.testing.assert_array_equal(conversions.goal_from_msg(msg), [3.0, -1.0, 5.0])


def test_a_goal_in_the_enu_twin_is_converted_to_ned() -> None:
    # ENU (east 2, north 3, up -5) is NED (north 3, east 2, down 5).
    msg = conversions.goal_to_msg((2.0, 3.0, -5.0), Time(), frame='map')
    np.testing.assert_array_equal(conversions.goal_from_msg(msg), [3.0, 2.0, 5.0])
    # Frame names are parameters: another pair is honoured, and the defaults are then unknown.
    renamed = conversions.goal_to_msg((2.0, 3.0, -5.0), Time(), frame='world_enu')
    np.testing.assert_array_equal(
        conversions.goal_from_msg(renamed, 'ned', 'world_enu'), [3.0, 2.0, 5.0])
    with pytest.raises(ValueError, match="'world_ned' is unknown"):
        conversions.goal_from_msg(conversions.goal_to_msg((1.0, 0.0, 0.0), Time()), 'ned',
                                  'world_enu')


@pytest.mark.parametrize('frame', ['odom', '', 'base_link_frd', '/map', 'World_ned'])
def test_a_goal_in_an_unknown_frame_is_refused_with_the_frames_known(frame: str) -> None:
    msg = conversions.goal_to_msg((1.0, 0.0, 0.0), Time(), frame=frame)
    with pytest.raises(ValueError) as error:
        conversions.goal_from_msg(msg)
    assert f'goal frame {frame!r} is unknown' in str(error.value)
    assert "'world_ned' (NED" in str(error.value) and "'map' (ENU" in str(error.value)


@pytest.mark.parametrize('frames, reason', [
    ({'world_frame': '', 'world_enu_frame': 'map'}, 'world_frame must be a frame id'),
    ({'world_frame': '/world_ned', 'world_enu_frame': 'map'}, 'no leading'),
    ({'world_frame': 'world ned', 'world_enu_frame': 'map'}, 'whitespace'),
    ({'world_frame': 'map', 'world_enu_frame': 'map'}, 'the frames must differ'),
])
def test_frame_names_are_checked(frames: dict, reason: str) -> None:
    with pytest.raises(ValueError, match=reason):
        conversions.check_frame_names(**frames)


def test_the_enu_conversion_is_its_own_inverse() -> None:
    point = np.array([1.5, -2.0, 3.25])
    np.testing.assert_array_equal(conversions.enu_to_ned(conversions.enu_to_ned(point)), point)


def test_clock_disagreement_says_what_to_set() -> None:
    assert clock_disagreement('odometry', 12.0, 12.0 + CLOCK_DISAGREEMENT_S, True) is None
    assert clock_disagreement('odometry', 12.0, 0.0, True) is None      # clock not started
    wall = clock_disagreement('odometry', 12.0, 1.8e9, False)
    assert wall is not None and 'use_sim_time true' in wall
    shared = clock_disagreement('thruster_state', 66.6, 9.9, True)
    assert shared is not None and '-r /clock:=<namespace>/clock' in shared
    assert hardware_prefix('/') == '' and hardware_prefix('/fleet/auv1') == 'fleet/auv1/'


def test_a_trajectory_message_carries_one_point_per_step() -> None:
    positions = np.array([[0.1, -0.2], [0.3, 0.4], [0.0, 1.0]])
    msg = conversions.trajectory_msg(['surge_starboard', 'sway'], positions, 0.1,
                                     Time(sec=7, nanosec=500_000_000))
    names, times, back = conversions.trajectory_from_msg(msg)
    assert names == ['surge_starboard', 'sway'] and msg.header.stamp.sec == 7
    np.testing.assert_array_equal(back, positions)
    np.testing.assert_allclose(times, [0.0, 0.1, 0.2], atol=1e-9)
    with pytest.raises(ValueError, match='positions'):
        conversions.trajectory_msg(['sway'], positions, 0.1, Time())


# --- Params files and the launch file -------------------------------------------------------

@pytest.mark.parametrize('name', PARAMS_FILES)
def test_the_shipped_params_files_are_keyed_for_any_namespace(name: str) -> None:
    data = yaml.safe_load((REPO_ROOT / 'config' / name).read_text())
    assert list(data) == ['/**'] and list(data['/**']) == ['ros__parameters']
    use_sim_time = data['/**']['ros__parameters'].get('use_sim_time')
    # The monitor and the recovery run on the mock's clock; the mock is the clock source.
    assert use_sim_time is (None if name == 'mock_vehicle.yaml' else True)


def test_a_params_file_applies_under_a_namespace(request, tmp_path: Path, probe) -> None:
    """The shipped file with one value changed, on a node under a nested namespace."""
    data = yaml.safe_load((REPO_ROOT / 'config' / 'fault_monitor.yaml').read_text())
    data['/**']['ros__parameters']['guard'] = 0.05
    params_file = tmp_path / 'fault_monitor.yaml'
    params_file.write_text(yaml.safe_dump(data))
    monitor = NodeProcess('fault_monitor_node', namespace_for(request) + '/fleet/auv1',
                          tmp_path / 'monitor.log', {}, params_file=params_file)
    try:
        assert probe.wait_for_node_ready(monitor.name, STARTUP_TIMEOUT_S), monitor.log()
        assert get_parameter(probe, monitor, 'guard') == 0.05
        assert get_parameter(probe, monitor, 'use_sim_time') is True
    finally:
        assert monitor.stop() == 0


def launch_arguments_by_ast() -> dict:
    """Return {name: keyword names} of every DeclareLaunchArgument call in the launch file."""
    tree = ast.parse(LAUNCH_FILE.read_text())
    found = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == \
                'DeclareLaunchArgument':
            assert isinstance(node.args[0], ast.Constant), ast.dump(node)
            found[node.args[0].value] = {k.arg for k in node.keywords}
    return found


def launch_importable() -> bool:
    """Return True if ROS's `launch` package imports (not the repository's launch/ folder)."""
    try:
        from launch import LaunchDescription  # noqa: F401
    except ImportError:
        return False
    return True


def test_the_launch_file_declares_nav2_bringup_arguments() -> None:
    """
    Imported when `launch` is importable (a ROS install), else parsed with ast (the venv).

    The pip/venv path has no launch wheels: there the declarations are read from the source.
    """
    if launch_importable():
        spec = importlib.util.spec_from_file_location('recovery_demo_launch', LAUNCH_FILE)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        arguments = module.generate_launch_description().get_launch_arguments()
        declared = {a.name: {'default_value', 'description'} for a in arguments
                    if a.description}
    else:
        declared = launch_arguments_by_ast()
    assert set(declared) == LAUNCH_ARGUMENTS
    assert all({'default_value', 'description'} <= keys for keys in declared.values()), declared


def test_the_launch_file_remaps_the_clock_and_reads_shipped_files() -> None:
    source = LAUNCH_FILE.read_text()
    assert "remappings=[('/clock', _clock_topic(namespace))]" in source
    for name in PARAMS_FILES + ('girona500.yaml',):
        assert f"'{name}'" in source and (REPO_ROOT / 'config' / name).is_file()


def test_the_launch_file_hands_its_vehicle_to_every_node() -> None:
    """vehicle_config:=<file> (e.g. the BlueROV2 Heavy's) reaches the three nodes (issue #29)."""
    source = LAUNCH_FILE.read_text()
    assert "vehicle = LaunchConfiguration('vehicle_config').perform(context)" in source
    # One Node call, in the loop over the three nodes, carries it.
    assert source.count('Node(') == 1 and 'for name in NODES:' in source
    assert "parameters=[*files, {'vehicle_config': vehicle," in source


# --- Goals at topic level -------------------------------------------------------------------

def reliable_volatile():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    # `ros2 topic pub`'s default profile.
    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def latched():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def test_goals_from_a_latched_and_a_default_publisher_reach_both_nodes(
        request, tmp_path: Path, probe) -> None:
    """
    A latched goal published before the nodes start, then `ros2 topic pub -w 2` in ENU.

    Each node logs the goal it took (NED); the mock vehicle's nominal controller flies toward
    it, and the recovery node's /diagnostics status gives the distance to it. Then an unknown
    frame: refused by both, with the reason.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import qos_profile_sensor_data

    namespace = namespace_for(request)
    first = probe.node.create_publisher(PointStamped, f'{namespace}/goal', latched())
    first.publish(conversions.goal_to_msg((0.0, -3.0, 0.0), Time()))        # NED: 3 m west
    mock = NodeProcess('mock_vehicle_node', namespace, tmp_path / 'mock.log',
                       {'real_time_factor': 5.0, 'publish_clock': True})
    recovery = NodeProcess('recovery_node', namespace, tmp_path / 'recovery.log',
                           {'use_sim_time': True}, own_clock=namespace)
    try:
        odometry = probe.subscribe(mock.topic('odometry'), Odometry, qos_profile_sensor_data)
        diagnostics = probe.subscribe('/diagnostics', DiagnosticArray)

        def position() -> np.ndarray:
            messages = odometry.snapshot()
            if not messages:
                return np.full(3, np.nan)
            p = messages[-1].pose.pose.position
            return np.array([p.x, p.y, p.z])

        def recovery_distance() -> float:
            for array in reversed(diagnostics.snapshot()):
                for status in array.status:
                    if status.name == f'{recovery.name}: recovery':
                        values = {kv.key: kv.value for kv in status.values}
                        return float(values['distance_to_goal_m'])
            return float('nan')

        assert probe.wait_for_node_ready(recovery.name, STARTUP_TIMEOUT_S), recovery.log()
        assert probe.wait_for(lambda: 'goal from topic: [0.0, -3.0, 0.0]' in mock.log() and
                              'goal (0.00, -3.00, 0.00) m NED' in recovery.log(), WAIT_S), (
            f'the latched goal did not reach both:\n{mock.log()}\n{recovery.log()}')
        assert probe.wait_for(lambda: position()[1] < -1.0, WAIT_S), mock.log()

        second = probe.node.create_publisher(PointStamped, f'{namespace}/goal',
                                             reliable_volatile())
        # What `ros2 topic pub --once -w 2` does: wait for both subscriptions, publish once.
        assert probe.wait_for(lambda: second.get_subscription_count() >= 2, WAIT_S)
        second.publish(conversions.goal_to_msg((0.0, 3.0, 0.0), Time(), frame='map'))
        # ENU: 3 m north, at the surface; NED (3, 0, 0).
        assert probe.wait_for(lambda: 'goal from topic: [3.0, 0.0, 0.0]' in mock.log() and
                              'goal (3.00, 0.00, 0.00) m NED' in recovery.log(), WAIT_S), (
            f'the goal in map did not reach both:\n{mock.log()}\n{recovery.log()}')
        assert probe.wait_for(lambda: position()[0] > 1.0, WAIT_S), mock.log()
        assert probe.wait_for(lambda: abs(recovery_distance() - np.hypot(
            *(position()[:2] - [3.0, 0.0]))) < 0.3, WAIT_S), recovery.log()

        second.publish(conversions.goal_to_msg((0.0, 0.0, 0.0), Time(), frame='odom'))
        refusal = "goal frame 'odom' is unknown: send it in 'world_ned' (NED"
        assert probe.wait_for(lambda: refusal in mock.log() and refusal in recovery.log(),
                              WAIT_S), f'{mock.log()}\n{recovery.log()}'
        assert 'incompatible QoS' not in mock.log() + recovery.log()
    finally:
        assert recovery.stop() == 0
        assert mock.stop() == 0


def test_the_nmpc_without_casadi_is_refused_with_what_to_install(monkeypatch) -> None:
    """Without CasADi (no rosdep key, so optional) the recovery node says what to install."""
    from auv_fault_recovery import recovery_node
    from auv_fault_recovery.core.recovery import default_values

    values = default_values()
    assert recovery_node._nmpc_unavailable({**values, 'strategy': 'mpc'}) is None   # installed
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, 'find_spec',
                        lambda name, *args: None if name == 'casadi' else real(name, *args))
    for overrides in ({'strategy': 'mpc'}, {'portfolio_mpc': True}):
        reason = recovery_node._nmpc_unavailable({**values, **overrides})
        assert reason is not None and 'pip install casadi' in reason
    assert recovery_node._nmpc_unavailable({**values, 'strategy': 'reallocation'}) is None
