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
The three nodes as managed (lifecycle) nodes, at topic level on real rclpy (issue #31 item 5).

Each node runs as its console script in a namespace of its own; the probe asks its state with
lifecycle_msgs/GetState on `<node>/get_state` and drives it with ChangeState on
`<node>/change_state`, as `ros2 lifecycle get/set` do. With autostart false a node starts
unconfigured and publishes none of its managed outputs; configure makes it inactive (still
silent), activate starts the outputs, deactivate stops them, and activating again resumes.
With the default autostart every node is active as soon as it answers, the recovery node only
after its warm-up. Where a test shows that something did not happen, it does so by a positive
event after the transition where it can (the mock's first step after an activation is the one
after its last), and otherwise by a short wait (QUIET_S) that the behaviour under test would
fill with messages.
"""

import json
from pathlib import Path
import signal
import subprocess
import time

from auv_fault_recovery import conversions
from auv_fault_recovery.core.model import FaultState, load_default_vehicle
from auv_fault_recovery.core.sim import initial_state
from builtin_interfaces.msg import Time
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from node_process import namespace_for, NodeProcess, set_parameters
import pytest

pytestmark = pytest.mark.ros

VEHICLE = load_default_vehicle()
N = VEHICLE.thruster_count
STEP_NS = 20_000_000         # the mock vehicle's default 50 Hz
STARTUP_TIMEOUT_S = 60.0     # wall: the recovery node answers once its kernels are loaded
CONFIGURE_TIMEOUT_S = 120.0  # wall: a configure compiles the recovery node's kernels
WAIT_S = 30.0                # wall: every wait on a message condition
SERVICE_TIMEOUT_S = 10.0     # wall: a lifecycle service to appear and answer
# Wall s of a stretch in which a node that still published would send many messages: the mock
# 100 odometry messages a second at 2x real time, the recovery node 20 setpoints.
QUIET_S = 0.5
IN_FLIGHT = 3                # messages sent before a deactivation that may still arrive after it
QUICK = {'max_generations': 30, 'deadline_s': 2.0, 'start_margin_s': 0.3, 'horizon_s': 20.0,
         'threads': 1, 'replan_deviation_m': 0.0, 'replan_end_error_m': 0.0}


def reliable(depth: int = 10, latched: bool = False):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def call(probe, srv_type, service: str, request, timeout: float = SERVICE_TIMEOUT_S):
    """Call a service of a node from the probe; return the response (fail on no answer)."""
    client = probe.node.create_client(srv_type, service)
    try:
        assert probe.wait_for(client.service_is_ready, SERVICE_TIMEOUT_S), \
            f'{service} is not available'
        future = client.call_async(request)
        assert probe.wait_for(future.done, timeout), f'no answer from {service}'
        return future.result()
    finally:
        probe.node.destroy_client(client)


def lifecycle_state(probe, node: NodeProcess) -> str:
    """Return the node's state label, as `ros2 lifecycle get` prints it."""
    return call(probe, GetState, f'{node.name}/get_state', GetState.Request()).current_state.label


def change_state(probe, node: NodeProcess, transition: int,
                 timeout: float = SERVICE_TIMEOUT_S) -> bool:
    """Trigger a transition (lifecycle_msgs/Transition id), as `ros2 lifecycle set`; success."""
    request = ChangeState.Request(transition=Transition(id=transition))
    return call(probe, ChangeState, f'{node.name}/change_state', request, timeout).success


@pytest.fixture
def start(request, tmp_path: Path, probe):
    """Return a function that starts a node in this test's namespace and waits until it answers."""
    started: list[NodeProcess] = []
    namespace = namespace_for(request)

    def run(node: str, env: dict | None = None, new_session: bool = False,
            own_clock: bool = False, **params) -> NodeProcess:
        process = NodeProcess(node, namespace, tmp_path / f'{node}.log', params, env=env,
                              new_session=new_session,
                              own_clock=namespace if own_clock else None)
        started.append(process)
        assert probe.wait_for_node_ready(process.name, STARTUP_TIMEOUT_S), (
            f'{process.name} does not answer (exit {process.proc.poll()}):\n{process.log()}')
        return process

    yield run
    for process in started:
        if process.proc.poll() is None:
            assert process.stop() == 0, process.log()


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def clock_s(msg) -> float:
    return msg.clock.sec + msg.clock.nanosec * 1e-9


# --- The mock vehicle ------------------------------------------------------------------------

def test_the_mock_vehicle_waits_unconfigured_and_steps_only_while_active(start, probe) -> None:
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    mock = start('mock_vehicle_node', autostart=False, real_time_factor=2.0)
    odometry = probe.subscribe(mock.topic('odometry'), Odometry, reliable(1000))
    clock = probe.subscribe(mock.topic('clock'), Clock, reliable(100))
    mode = probe.subscribe(mock.topic('control_mode'), String, reliable(10, latched=True))
    assert lifecycle_state(probe, mock) == 'unconfigured'
    [read_only] = set_parameters(probe, mock, autostart=True)
    assert not read_only.successful
    assert not change_state(probe, mock, Transition.TRANSITION_ACTIVATE)    # not from here
    assert lifecycle_state(probe, mock) == 'unconfigured'
    # The managed publishers exist in every state: the probe is matched before anything flows.
    assert probe.wait_for_publishers(mock.topic('odometry'), WAIT_S)

    assert change_state(probe, mock, Transition.TRANSITION_CONFIGURE)
    assert lifecycle_state(probe, mock) == 'inactive'
    assert not odometry.wait_for_count(1, QUIET_S), 'odometry from an inactive mock'
    assert not clock.snapshot() and not mode.snapshot()

    assert change_state(probe, mock, Transition.TRANSITION_ACTIVATE)
    assert lifecycle_state(probe, mock) == 'active'
    assert odometry.wait_for_count(10, WAIT_S), mock.log()
    # Its first steps are the first of the simulation: none ran before the activation (the
    # inactive stretch alone would have been 50 steps; a first message or two could go before
    # the publisher matched the probe).
    assert stamp_ns(odometry.snapshot()[0]) <= IN_FLIGHT * STEP_NS
    assert clock.wait_for_count(1, WAIT_S) and clock_s(clock.snapshot()[0]) == 0.0
    assert mode.wait_for(lambda msgs: [m.data for m in msgs] == ['nominal'], WAIT_S)

    assert change_state(probe, mock, Transition.TRANSITION_DEACTIVATE)
    assert lifecycle_state(probe, mock) == 'inactive'
    count = len(odometry.snapshot())
    # The pause under test: at 2x real time it would bring 50 more messages.
    assert not odometry.wait_for(lambda msgs: len(msgs) > count + IN_FLIGHT, QUIET_S), \
        'odometry goes on after the deactivation'
    paused = odometry.snapshot()

    assert change_state(probe, mock, Transition.TRANSITION_ACTIVATE)
    assert lifecycle_state(probe, mock) == 'active'
    assert odometry.wait_for_count(len(paused) + 10, WAIT_S), mock.log()
    # Resumed where it stopped: no step while inactive, though wall time went on (50 steps
    # of it at least; the next message is the next step, unless the probe fell behind).
    gap = stamp_ns(odometry.snapshot()[len(paused)]) - stamp_ns(paused[-1])
    assert STEP_NS <= gap <= IN_FLIGHT * STEP_NS, gap
    stamps = [stamp_ns(m) for m in odometry.snapshot()]
    assert stamps == sorted(set(stamps))
    assert 'simulation paused at sim time' in mock.log()


@pytest.mark.parametrize('node', ['mock_vehicle_node', 'fault_monitor_node'])
def test_by_default_a_node_is_active_as_it_answers(start, probe, node: str) -> None:
    process = start(node)
    assert lifecycle_state(probe, process) == 'active'
    assert 'autostart: active' in process.log()


# --- The fault monitor -----------------------------------------------------------------------

def monitor_arrays(inbox, monitor: NodeProcess) -> list:
    """Return the monitor's diagnostic arrays (one status per thruster)."""
    prefix = f'{monitor.name}: thruster '
    return [a for a in inbox.snapshot() if a.status and a.status[0].name.startswith(prefix)]


def not_monitored(inbox, monitor: NodeProcess, state: str, after: int = 0) -> bool:
    """Wait for an array of STALE 'not monitored: <state>' statuses after the first `after`."""
    from diagnostic_msgs.msg import DiagnosticStatus

    def found(_) -> bool:
        return any(all(s.level == DiagnosticStatus.STALE and s.message == f'not monitored: '
                       f'{state}' for s in a.status) and len(a.status) == N
                   for a in monitor_arrays(inbox, monitor)[after:])
    return inbox.wait_for(found, WAIT_S)


def test_the_fault_monitor_reports_only_while_active(start, probe) -> None:
    """
    Unconfigured and inactive: no thruster_faults, STALE diagnostics saying why.

    Active: the faults (healthy at first), then the dead thruster the mock flies with; inactive
    again: STALE; active again: the faults known so far, published at once.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    mock = start('mock_vehicle_node', real_time_factor=2.0, goal_x=100.0)
    clock = probe.subscribe(mock.topic('clock'), Clock)
    diagnostics = probe.subscribe('/diagnostics', DiagnosticArray, 100)
    monitor = start('fault_monitor_node', own_clock=True, autostart=False, use_sim_time=True)
    faults = probe.subscribe(monitor.topic('thruster_faults'), Float64MultiArray,
                             reliable(10, latched=True))

    def reports() -> list:
        return [conversions.fault_state_from_msg(m, N) for m in faults.snapshot()]

    assert lifecycle_state(probe, monitor) == 'unconfigured'
    # Diagnostics periods of the mock's sim time have passed: a latched report would be here.
    assert not_monitored(diagnostics, monitor, 'unconfigured'), monitor.log()
    assert not faults.wait_for_count(1, QUIET_S), 'thruster_faults from an unconfigured monitor'

    assert change_state(probe, monitor, Transition.TRANSITION_CONFIGURE)
    assert not_monitored(diagnostics, monitor, 'inactive',
                         after=len(monitor_arrays(diagnostics, monitor))), monitor.log()
    assert not faults.snapshot(), 'thruster_faults from an inactive monitor'

    assert change_state(probe, monitor, Transition.TRANSITION_ACTIVATE)
    assert lifecycle_state(probe, monitor) == 'active'
    assert faults.wait_for_count(1, WAIT_S) and reports()[0].is_healthy
    assert clock.wait_for_count(1, WAIT_S)
    fault_time = round(clock_s(clock.snapshot()[-1])) + 2.0     # after the detector's settling
    [result] = set_parameters(probe, mock, atomically=True, fault_thruster=0,
                              fault_type='dead', fault_start_time=fault_time)
    assert result.successful, result.reason
    dead = FaultState.with_dead(N, [0])
    assert faults.wait_for(lambda _: dead in reports(), WAIT_S), monitor.log()

    assert change_state(probe, monitor, Transition.TRANSITION_DEACTIVATE)
    assert not_monitored(diagnostics, monitor, 'inactive',
                         after=len(monitor_arrays(diagnostics, monitor))), monitor.log()
    count = len(faults.snapshot())

    assert change_state(probe, monitor, Transition.TRANSITION_ACTIVATE)
    assert faults.wait_for_count(count + 1, WAIT_S), monitor.log()
    assert reports()[count] == dead          # what it knew, again at the activation
    assert 'lifecycle: activate -> active' in monitor.log()


# --- The recovery node -----------------------------------------------------------------------

class StandInVehicle:
    """Odometry of a vehicle at rest (20 Hz, the probe's clock), a latched goal and faults."""

    def __init__(self, probe, namespace: str) -> None:
        from nav_msgs.msg import Odometry
        from rclpy.qos import qos_profile_sensor_data
        from std_msgs.msg import Float64MultiArray

        self.node = probe.node
        self.state = initial_state(VEHICLE, position=(0.0, 0.0, 5.0))
        self.odometry = self.node.create_publisher(Odometry, f'{namespace}/odometry',
                                                   qos_profile_sensor_data)
        self.faults = self.node.create_publisher(Float64MultiArray,
                                                 f'{namespace}/thruster_faults',
                                                 reliable(1, latched=True))
        self.goal = self.node.create_publisher(conversions.PointStamped, f'{namespace}/goal',
                                               reliable(1, latched=True))
        self.node.create_timer(0.05, self.publish_odometry)

    def publish_odometry(self) -> None:
        self.odometry.publish(conversions.state_to_odometry(
            self.state, self.node.get_clock().now().to_msg()))

    def break_thruster(self, index: int) -> None:
        self.goal.publish(conversions.goal_to_msg((3.0, 0.0, 5.0), Time()))
        self.faults.publish(conversions.fault_state_to_msg(FaultState.with_dead(N, [index]),
                                                           VEHICLE.thruster_names))


def statuses(inbox) -> list:
    return [json.loads(m.data) for m in inbox.snapshot()]


def test_the_recovery_node_plans_only_while_active_for_the_fault_it_remembers(
        start, probe) -> None:
    """
    A fault told to an unconfigured node is remembered; it is planned for at the activation.

    Not active: no setpoints and no plan, the status says why. Deactivated while it commands:
    one zero command, then none; activated again: a new plan for the same fault, and commands
    again.
    """
    from std_msgs.msg import Float64MultiArray, String

    recovery = start('recovery_node', autostart=False, **QUICK)
    status = probe.subscribe(recovery.topic('recovery/status'), String, reliable(200, True))
    plans = probe.subscribe(recovery.topic('recovery/plan'), String, reliable(10, True))
    setpoints = probe.subscribe(recovery.topic('thruster_setpoints'), Float64MultiArray,
                                reliable(1000))
    assert lifecycle_state(probe, recovery) == 'unconfigured'
    StandInVehicle(probe, recovery.namespace).break_thruster(0)

    def last(predicate) -> bool:
        return status.wait_for(lambda msgs: bool(msgs) and predicate(json.loads(msgs[-1].data)),
                               WAIT_S)
    assert last(lambda s: s['lifecycle_state'] == 'unconfigured' and s['faults'][0] == 'dead'
                and 'not commanding' in s['reason']), statuses(status)[-1:]
    assert 'received while unconfigured' in recovery.log()

    assert change_state(probe, recovery, Transition.TRANSITION_CONFIGURE, CONFIGURE_TIMEOUT_S)
    assert lifecycle_state(probe, recovery) == 'inactive'
    assert last(lambda s: s['lifecycle_state'] == 'inactive' and s['state'] == 'idle')
    assert not setpoints.wait_for_count(1, QUIET_S), 'setpoints from an inactive node'
    assert not plans.snapshot(), 'a plan from an inactive node'

    assert change_state(probe, recovery, Transition.TRANSITION_ACTIVATE)
    assert lifecycle_state(probe, recovery) == 'active'
    assert plans.wait_for_count(1, WAIT_S), recovery.log()
    assert setpoints.wait_for_count(5, WAIT_S)
    assert any(s['state'] == 'planning' and s['lifecycle_state'] == 'active'
               for s in statuses(status))

    assert change_state(probe, recovery, Transition.TRANSITION_DEACTIVATE)
    assert lifecycle_state(probe, recovery) == 'inactive'
    assert last(lambda s: s['lifecycle_state'] == 'inactive' and s['state'] == 'idle' and
                s['faults'][0] == 'dead')

    def stopped(msgs: list) -> bool:        # the last command, zero thrust (the hold's is not)
        return bool(msgs) and not any(msgs[-1].data)
    assert setpoints.wait_for(stopped, WAIT_S), setpoints.snapshot()[-1:]
    count = len(setpoints.snapshot())
    # The stretch under test: 10 control ticks at 20 Hz if it still commanded.
    assert not setpoints.wait_for_count(count + 1, QUIET_S), 'setpoints after the zero command'

    assert change_state(probe, recovery, Transition.TRANSITION_ACTIVATE)
    assert plans.wait_for_count(2, WAIT_S), recovery.log()      # a new plan, same fault
    assert setpoints.wait_for_count(count + 5, WAIT_S)
    assert json.loads(plans.snapshot()[-1].data)['driven_thrusters'] == \
        json.loads(plans.snapshot()[0].data)['driven_thrusters']


def test_by_default_the_recovery_node_is_active_once_its_kernels_are_ready(
        start, probe) -> None:
    from std_msgs.msg import String

    recovery = start('recovery_node', **QUICK)
    assert lifecycle_state(probe, recovery) == 'active'
    status = probe.subscribe(recovery.topic('recovery/status'), String, reliable(10, True))
    assert status.wait_for(lambda msgs: bool(msgs) and json.loads(msgs[-1].data)[
        'lifecycle_state'] == 'active', WAIT_S)
    log = recovery.log()
    order = ['lifecycle: configuring', 'rollout kernels ready', 'lifecycle: configure -> inactive',
             'lifecycle: activate -> active', 'autostart: active']
    assert all(line in log for line in order), log
    assert [log.index(line) for line in order] == sorted(log.index(line) for line in order), log


def test_the_recovery_node_says_it_is_warming_up_until_its_kernels_are_ready(
        start, probe) -> None:
    # Issue #29 item 6: while it compiles (or loads) its kernels, recovery/status says so.
    from std_msgs.msg import String

    recovery = start('recovery_node', autostart=False, **QUICK)
    status = probe.subscribe(recovery.topic('recovery/status'), String, reliable(10, True))
    assert change_state(probe, recovery, Transition.TRANSITION_CONFIGURE, WAIT_S)
    assert status.wait_for(lambda msgs: any(json.loads(m.data)['lifecycle_state'] == 'inactive'
                                            for m in msgs), WAIT_S), recovery.log()
    seen = statuses(status)
    warming = [i for i, s in enumerate(seen) if s['warming_up']]
    ready = [i for i, s in enumerate(seen) if s['lifecycle_state'] == 'inactive']
    assert warming and ready and warming[0] < ready[0], seen
    assert seen[warming[0]]['reason'].startswith('warming up: ') and \
        'girona500' in seen[warming[0]]['reason']
    assert not any(s['warming_up'] for s in seen[ready[0]:])


def test_ctrl_c_during_a_configure_asked_for_abandons_the_warm_up(
        start, probe, tmp_path: Path) -> None:
    """
    `ros2 lifecycle set <node> configure` on a cold numba cache, then a terminal's Ctrl-C.

    The configure runs in the executor (the service), not before spinning: a stop abandons its
    warm-up there too (issue #32), and the node exits 0 at once, without a traceback.
    """
    recovery = start('recovery_node', env={'NUMBA_CACHE_DIR': str(tmp_path / 'numba_cache')},
                     new_session=True, autostart=False)
    client = probe.node.create_client(ChangeState, f'{recovery.name}/change_state')
    try:
        assert probe.wait_for(client.service_is_ready, SERVICE_TIMEOUT_S)
        client.call_async(ChangeState.Request(
            transition=Transition(id=Transition.TRANSITION_CONFIGURE)))
        assert probe.wait_for(lambda: 'compiling the rollout kernels' in recovery.log(),
                              WAIT_S), recovery.log()
        recovery.signal_group(signal.SIGINT)
        time.sleep(0.02)    # the gap between the terminal's and launch's signals is tested
        recovery.signal(signal.SIGINT)
        try:
            code = recovery.proc.wait(timeout=5.0)    # before launch would send SIGTERM
        except subprocess.TimeoutExpired:
            code = None
        assert recovery.stop() == 0 and code == 0, recovery.log()[-4000:]
    finally:
        probe.node.destroy_client(client)
    log = recovery.log()
    assert 'Traceback' not in log and 'rollout kernels ready' not in log, log[-4000:]


@pytest.mark.parametrize('module, cls', [('fault_monitor_node', 'FaultMonitorNode'),
                                         ('mock_vehicle_node', 'MockVehicleNode')])
def test_a_destroyed_managed_node_leaves_the_graph(module, cls, ros_context, probe) -> None:
    # rclpy's LifecycleNode keeps its node handle alive in its state machine: without the
    # base's destroy_node, an in-process node stayed on the graph until the process ended
    # (and the next test saw a node of that name that was not its own).
    import importlib
    node = getattr(importlib.import_module(f'auv_fault_recovery.{module}'), cls)(
        context=ros_context)
    name = node.get_name()
    assert probe.wait_for_node(name, 10.0)
    node.destroy_node()
    assert probe.wait_for_node_gone(name, 10.0)
