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
Two vehicles side by side under namespaces, each with its own clock and fault (issue #31).

Each vehicle is the three nodes under its namespace, as the launch file starts them: the mock
vehicle publishes <ns>/clock, the fault monitor and the recovery node run on sim time with
/clock remapped to it. The two mocks start apart (east 0 and 20 m) so that a message of one in
the other's topics would show. Each gets another dead thruster; each monitor must isolate its
own, each recovery plan for its own and command it zero, and nothing may be on /clock.
"""

import json
from pathlib import Path

from auv_fault_recovery import conversions
from auv_fault_recovery.core.model import FaultState, load_default_vehicle
from builtin_interfaces.msg import Time
from node_process import namespace_for, NodeProcess, set_parameters
import numpy as np

VEHICLE = load_default_vehicle()
N = VEHICLE.thruster_count
STARTUP_TIMEOUT_S = 90.0     # two recovery nodes load their kernels at once on two cores
WAIT_S = 90.0                # two vehicles planning at once
EAST_M = (0.0, 20.0)         # where each mock starts, NED east
DEAD = (0, 1)                # surge_port on the first, surge_starboard on the second
RTF = 1.0


def latched():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Fleet:
    """The nodes of each vehicle, and what the probe hears on each vehicle's topics."""

    def __init__(self, probe, base: str, tmp_path: Path) -> None:
        from nav_msgs.msg import Odometry
        from rclpy.qos import qos_profile_sensor_data
        from std_msgs.msg import Float64MultiArray, String

        self.probe = probe
        self.namespaces = [f'{base}/auv{i + 1}' for i in range(len(EAST_M))]
        self.processes: list[NodeProcess] = []
        self.odometry, self.faults, self.setpoints, self.status = [], [], [], []
        for i, namespace in enumerate(self.namespaces):
            log = tmp_path / f'auv{i + 1}'
            self.processes += [
                NodeProcess('mock_vehicle_node', namespace, Path(f'{log}_mock.log'), {
                    'real_time_factor': RTF, 'publish_clock': True, 'initial_y': EAST_M[i],
                    'initial_z': 5.0, 'seed': i}),
                NodeProcess('fault_monitor_node', namespace, Path(f'{log}_monitor.log'),
                            {'use_sim_time': True}, own_clock=namespace),
                NodeProcess('recovery_node', namespace, Path(f'{log}_recovery.log'),
                            {'use_sim_time': True, 'threads': 1}, own_clock=namespace)]
            self.odometry.append(probe.subscribe(f'{namespace}/odometry', Odometry,
                                                 qos_profile_sensor_data))
            self.faults.append(probe.subscribe(f'{namespace}/thruster_faults',
                                               Float64MultiArray, latched()))
            self.setpoints.append(probe.subscribe(f'{namespace}/thruster_setpoints',
                                                  Float64MultiArray, 100))
            self.status.append(probe.subscribe(f'{namespace}/recovery/status', String,
                                               latched()))

    def node(self, vehicle: int, name: str) -> NodeProcess:
        return next(p for p in self.processes
                    if p.name == f'{self.namespaces[vehicle]}/{name}')

    def logs(self) -> str:
        return '\n'.join(f'--- {p.name}\n{p.log()[-3000:]}' for p in self.processes)

    def states(self, vehicle: int) -> list:
        return [json.loads(m.data)['state'] for m in self.status[vehicle].snapshot()]

    def stop(self) -> list:
        # The clock sources last, as the demo stops them: a node on sim time whose clock had
        # stopped once hung in its shutdown (the watchdog fired; reported, not hidden here).
        order = sorted(self.processes, key=lambda p: p.name.endswith('/mock_vehicle_node'))
        return [p.stop() for p in order]


def ready(messages: list) -> bool:
    """Return True once the last status says a fault would plan at once (odometry, goal in)."""
    return bool(messages) and 'ready' in json.loads(messages[-1].data)['reason']


def test_two_vehicles_with_their_own_clocks_recover_independently(
        request, tmp_path: Path, probe) -> None:
    from geometry_msgs.msg import PointStamped

    fleet = Fleet(probe, namespace_for(request), tmp_path)
    codes: list = []
    try:
        for vehicle, namespace in enumerate(fleet.namespaces):
            assert probe.wait_for_node_ready(f'{namespace}/recovery_node', STARTUP_TIMEOUT_S), \
                fleet.logs()
            goal = probe.node.create_publisher(PointStamped, f'{namespace}/goal', latched())
            goal.publish(conversions.goal_to_msg((20.0, EAST_M[vehicle], 5.0), Time()))
        # Both recoveries ready to plan at once: odometry and goal in, all healthy.
        for vehicle in range(2):
            assert fleet.status[vehicle].wait_for(ready, WAIT_S), fleet.logs()
        for vehicle in range(2):
            [result] = set_parameters(probe, fleet.node(vehicle, 'mock_vehicle_node'),
                                      atomically=True, fault_thruster=DEAD[vehicle],
                                      fault_type='dead')
            assert result.successful, result.reason
        for vehicle in range(2):
            expected = FaultState.with_dead(N, [DEAD[vehicle]])
            assert fleet.faults[vehicle].wait_for(
                lambda msgs: msgs and conversions.fault_state_from_msg(msgs[-1], N) ==
                expected, WAIT_S), fleet.logs()
            assert fleet.status[vehicle].wait_for(
                lambda _: 'executing' in fleet.states(vehicle), WAIT_S), fleet.logs()
        for vehicle in range(2):
            # 'executing' comes with the plan, which takes over a lead time later (the hold
            # until then): wait for the plan's own commands, the other's dead one flying.
            assert fleet.setpoints[vehicle].wait_for(
                lambda msgs, other=DEAD[1 - vehicle]: any(m.data[other] != 0.0 for m in msgs),
                WAIT_S), fleet.logs()
    finally:
        codes = fleet.stop()
    assert codes == [0] * len(codes)

    for vehicle in range(2):
        # Its own fault only, ever; its own dead thruster never commanded; its own lane.
        reported = [conversions.fault_state_from_msg(m, N)
                    for m in fleet.faults[vehicle].snapshot()]
        assert all(f in (FaultState.healthy(N), FaultState.with_dead(N, [DEAD[vehicle]]))
                   for f in reported), reported
        commands = np.array([m.data for m in fleet.setpoints[vehicle].snapshot()])
        assert commands.size and np.all(commands[:, DEAD[vehicle]] == 0.0)
        assert np.any(commands[:, DEAD[1 - vehicle]] != 0.0)   # the other's dead one flies
        east = np.array([m.pose.pose.position.y for m in fleet.odometry[vehicle].snapshot()])
        assert np.all(np.abs(east - EAST_M[vehicle]) < 8.0), (vehicle, east.min(), east.max())
        monitor_log = fleet.node(vehicle, 'fault_monitor_node').log()
        assert 'ahead of the clock' not in monitor_log and 'Warned once' not in monitor_log
        assert 'Warned once' not in fleet.node(vehicle, 'recovery_node').log()
    assert probe.node.count_publishers('/clock') == 0


def test_each_vehicle_publishes_its_own_clock_and_namespaced_diagnostics(
        request, tmp_path: Path, probe) -> None:
    """Graph and names only: two mocks and two monitors, no recovery node."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock

    base = namespace_for(request)
    processes = []
    for i in range(2):
        namespace = f'{base}/auv{i + 1}'
        processes += [
            NodeProcess('mock_vehicle_node', namespace, tmp_path / f'mock{i}.log',
                        {'real_time_factor': 2.0, 'publish_clock': True}),
            NodeProcess('fault_monitor_node', namespace, tmp_path / f'monitor{i}.log',
                        {'use_sim_time': True}, own_clock=namespace)]
    diagnostics = probe.subscribe('/diagnostics', DiagnosticArray)
    clocks = [probe.subscribe(f'{base}/auv{i + 1}/clock', Clock) for i in range(2)]
    try:
        for clock in clocks:
            assert clock.wait_for_count(5, STARTUP_TIMEOUT_S)

        def names() -> set:
            return {s.name for a in diagnostics.snapshot() for s in a.status}
        expected = {f'{base}/auv{i + 1}/fault_monitor_node: thruster {n}'
                    for i in range(2) for n in VEHICLE.thruster_names}
        assert probe.wait_for(lambda: expected <= names(), STARTUP_TIMEOUT_S), names()
        hardware = {s.hardware_id for a in diagnostics.snapshot() for s in a.status
                    if s.name in expected}
        assert hardware == {f'{base.strip("/")}/auv{i + 1}/{VEHICLE.name}/{n}'
                            for i in range(2) for n in VEHICLE.thruster_names}
        assert probe.node.count_publishers('/clock') == 0
        for i in range(2):
            # The graph may know an endpoint a moment before the node that owns it
            # ('_NODE_NAME_UNKNOWN_'): wait for it to resolve.
            def clock_publishers(i=i) -> list:
                info = probe.node.get_publishers_info_by_topic(f'{base}/auv{i + 1}/clock')
                return [(p.node_namespace, p.node_name) for p in info]
            owner = [(f'{base}/auv{i + 1}', 'mock_vehicle_node')]
            assert probe.wait_for(lambda: clock_publishers() == owner, 10.0), \
                clock_publishers()
    finally:
        codes = [p.stop() for p in processes]
    assert codes == [0] * len(codes)
