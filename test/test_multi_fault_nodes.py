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
Several faults at once at topic level (issue #30): the mock vehicle and the fault monitor.

Both console scripts on loopback DDS in the test's namespace, the monitor on the mock's clock.
The mock's nominal controller flies toward a far goal north, so that both surge thrusters are
commanded hard all along (the evidence the monitor needs). Two faults are set through the mock's
fault arrays with its parameter service (rclpy's AsyncParameterClient, as `ros2 param set`
does), atomically, both starting in the same sim step, or the second 2 s after the first. The
monitor must isolate both, and no report of thruster_faults may ever name a thruster that did
not fail. Times are sim times: a report is dated by the mock's clock when it arrives, and the
isolation by the stamp of the sample the monitor isolated it on (its log line).
"""

from collections.abc import Callable
import math
import re

from auv_fault_recovery import conversions
from auv_fault_recovery.core.model import FaultState, load_default_vehicle
from node_process import get_parameter, NodeProcess, set_parameters
import pytest

pytestmark = pytest.mark.ros

VEHICLE = load_default_vehicle()
N = VEHICLE.thruster_count
NAMES = VEHICLE.thruster_names
STARTUP_TIMEOUT_S = 30.0
WAIT_S = 60.0               # wall-time bound of every wait on a condition
# Sim s from a fault's start within which the monitor must isolate it: bench_fdi measured the
# double faults' p95 at 1.3 s (doc/results.md, #30; here both took under 0.2 s). A loaded
# machine's executor lag is not the detector's: the bound is on the isolating sample's stamp.
ISOLATION_BOUND_S = 1.5
ISOLATION_LOG = re.compile(r'thruster faults at ([0-9.]+) s: (.+)')


@pytest.fixture
def start(start_in_namespace) -> Callable[..., NodeProcess]:
    """Return conftest's start_in_namespace (run(node, own_clock=False, **params))."""
    return start_in_namespace


def latched_qos():
    from rclpy.qos import DurabilityPolicy
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy

    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Watch:
    """The mock's clock and every thruster_faults report, dated by that clock on arrival."""

    def __init__(self, probe, vehicle: NodeProcess, monitor: NodeProcess) -> None:
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Float64MultiArray

        self.probe = probe
        self.clock = probe.subscribe(vehicle.topic('clock'), Clock)
        self.reports: list[tuple[float, FaultState]] = []
        probe.node.create_subscription(Float64MultiArray, monitor.topic('thruster_faults'),
                                       self._on_faults, latched_qos())

    def sim_now(self) -> float:
        msgs = self.clock.messages
        return msgs[-1].clock.sec + msgs[-1].clock.nanosec * 1e-9 if msgs else 0.0

    def _on_faults(self, msg) -> None:
        faults = conversions.fault_state_from_msg(msg, N)
        with self.probe.condition:
            self.reports.append((self.sim_now(), faults))
            self.probe.condition.notify_all()

    def named(self, faults: FaultState) -> set:
        return {i for i in range(N) if faults.kind(i) != 'healthy'}

    def wait_for_named(self, thrusters: set) -> bool:
        """Wait for a report naming every one of `thrusters`."""
        return self.probe.wait_for(
            lambda: any(thrusters <= self.named(f) for _, f in list(self.reports)), WAIT_S)


def wait_until_monitoring(probe, monitor: NodeProcess) -> bool:
    """Wait for diagnostics showing the monitor predicts thrust from the mock's samples."""
    from diagnostic_msgs.msg import DiagnosticArray

    inbox = probe.subscribe('/diagnostics', DiagnosticArray)

    def monitoring(arrays: list) -> bool:
        return any(float(kv.value) != 0.0 for a in arrays if a.status and
                   a.status[0].name.startswith(f'{monitor.name}: thruster ')
                   for s in a.status for kv in s.values if kv.key == 'expected_thrust')
    return inbox.wait_for(monitoring, WAIT_S)


def set_typed(probe, node: NodeProcess, *parameters) -> list:
    """Set parameters of the types given (not inferred from the values), one by one."""
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(probe.node, node.name)
    assert client.wait_for_services(timeout_sec=STARTUP_TIMEOUT_S)
    future = client.set_parameters(list(parameters))
    assert probe.wait_for(future.done, STARTUP_TIMEOUT_S), 'no answer from the parameter service'
    return list(future.result().results)


def isolations(monitor: NodeProcess) -> list[tuple[float, str]]:
    """Return the monitor's isolation log lines: (sample stamp s, what it reported)."""
    return [(float(m.group(1)), m.group(2)) for m in ISOLATION_LOG.finditer(monitor.log())]


def first_isolation(monitor: NodeProcess, name: str) -> float | None:
    """Return the stamp of the first isolation line naming thruster `name`, None if none."""
    return next((t for t, text in isolations(monitor)
                 if re.search(rf'\b{name}\b', text)), None)


@pytest.mark.parametrize('gap_s', [0.0, 2.0], ids=['same_step', 'two_seconds_apart'])
def test_two_faults_set_through_the_arrays_are_both_isolated(start, probe,
                                                             gap_s: float) -> None:
    # 2x real time keeps the monitor's queue short on a loaded machine (as the single-fault
    # test in test_fault_monitor_node.py).
    vehicle = start('mock_vehicle_node', real_time_factor=2.0, publish_clock=True,
                    goal_x=100.0)
    monitor = start('fault_monitor_node', own_clock=True, use_sim_time=True)
    watch = Watch(probe, vehicle, monitor)
    assert probe.wait_for(lambda: bool(watch.reports), WAIT_S), monitor.log()
    assert watch.reports[0][1].is_healthy
    assert wait_until_monitoring(probe, monitor), f'no samples:\n{monitor.log()}'

    first = math.ceil(watch.sim_now()) + 2.0
    injected = {0: ('dead', 0.0, first), 1: ('partial', 0.4, first + gap_s)}
    # All four arrays at once (set_parameters_atomically), so that the set is never half made.
    [result] = set_parameters(
        probe, vehicle, atomically=True, fault_thrusters=['surge_port', 'surge_starboard'],
        fault_types=[kind for kind, _, _ in injected.values()],
        fault_values=[value for _, value, _ in injected.values()],
        fault_start_times=[at for _, _, at in injected.values()])
    assert result.successful, result.reason
    assert get_parameter(probe, vehicle, 'fault_types') == ['dead', 'partial']
    assert watch.wait_for_named(set(injected)), (
        f'not both isolated: {[(t, str(f)) for t, f in watch.reports]}\n{monitor.log()[-4000:]}'
        f'\n{vehicle.log()[-3000:]}')
    # The truth in the mock: each from its own step.
    log = vehicle.log()
    truths = re.findall(r'true fault at sim time ([0-9.]+) s: (.+) \(not published\)', log)
    assert 'surge_port dead' in truths[0][1], truths
    assert 'surge_starboard partial (efficiency 0.4' in truths[-1][1], truths
    if gap_s > 0.0:
        assert len(truths) == 2 and float(truths[1][0]) - float(truths[0][0]) == \
            pytest.approx(gap_s, abs=0.011), truths

    for index, (kind, _, at) in injected.items():
        isolated = first_isolation(monitor, NAMES[index])
        assert isolated is not None and at < isolated <= at + ISOLATION_BOUND_S, (
            f'{NAMES[index]} isolated at {isolated} s for a fault at {at:.2f} s\n'
            f'{monitor.log()[-4000:]}')
    # Never a healthy thruster named, in any report, before or after the isolation.
    wrong = [(t, str(f)) for t, f in watch.reports if not watch.named(f) <= set(injected)]
    assert wrong == [], wrong
    final = watch.reports[-1][1]
    assert final.kind(0) == 'dead' and final.kind(1) == 'partial', final
    assert final.efficiency[1] == pytest.approx(0.4, abs=0.1), final
    assert monitor.stop() == 0
    assert vehicle.stop() == 0


def test_a_bad_fault_list_is_refused_with_the_reason_and_changes_nothing(start,
                                                                         probe) -> None:
    from rclpy.parameter import Parameter

    vehicle = start('mock_vehicle_node', real_time_factor=2.0, publish_clock=False)
    [ok] = set_parameters(probe, vehicle, atomically=True, fault_thrusters=['sway', '0'],
                          fault_types=['partial', 'dead'], fault_values=[0.5, 0.0],
                          fault_start_times=[1e6, 1e6])
    assert ok.successful, ok.reason
    for values, reason in [
        ({'fault_types': ['dead']}, 'fault_thrusters has 2 entries for the 1 of fault_types'),
        ({'fault_types': ['partial', 'exploded']}, 'fault_types[1] must be one of'),
        ({'fault_thrusters': ['sway', 'rudder']}, 'fault_thrusters[1]: unknown thruster'),
        ({'fault_thrusters': ['sway', '7']}, 'thruster index 7 is out of range'),
        ({'fault_thrusters': ['sway', 'sway']}, 'sway fails twice'),
        ({'fault_values': [1.5, 0.0]}, 'fault_values[0] (efficiency) in [0, 1]'),
        ({'fault_values': [0.5]}, 'fault_values has 1 entries for the 2'),
        ({'fault_start_times': [-1.0, 0.0]}, 'a fault starts at a sim time in [0'),
        ({'fault_types': ['stuck', 'dead'], 'fault_values': [0.9, 0.0]},
         'within sway limits'),
        ({'fault_thruster': 4, 'fault_type': 'dead'}, 'sway fails twice'),
    ]:
        [result] = set_parameters(probe, vehicle, atomically=True, **values)
        assert not result.successful, values
        assert reason in result.reason, (values, result.reason)
    assert get_parameter(probe, vehicle, 'fault_thrusters') == ['sway', '0']
    assert get_parameter(probe, vehicle, 'fault_types') == ['partial', 'dead']
    assert list(get_parameter(probe, vehicle, 'fault_values')) == [0.5, 0.0]
    # One by one, as successive `ros2 param set`: fault_types empty (`[]`, which ros2 param
    # sends as a bool[]) disarms the arrays, then the others change freely (integers as
    # int[], an empty list as rclpy's byte[]) and fault_types comes last.
    [result] = set_typed(probe, vehicle, Parameter('fault_types', Parameter.Type.BOOL_ARRAY, []))
    assert result.successful, result.reason
    for name, value in (('fault_thrusters', [4]), ('fault_values', [0]),
                        ('fault_start_times', []), ('fault_types', ['dead'])):
        [result] = set_parameters(probe, vehicle, **{name: value})
        assert result.successful, (name, value, result.reason)
    assert get_parameter(probe, vehicle, 'fault_thrusters') == ['4']
    assert probe.wait_for(lambda: 'true fault at sim time' in vehicle.log() and
                          'sway dead' in vehicle.log(), WAIT_S), vehicle.log()
    assert vehicle.stop() == 0
