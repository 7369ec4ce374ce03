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
Topic-level tests of fault_monitor_node: the console script on loopback DDS, probed with rclpy.

The monitor runs with use_sim_time in a namespace of its own. A synthetic vehicle in the probe
publishes /clock and thruster_state (stamped commands and thrust) one 50 Hz sim step per tick of
a wall timer (faster than real time), generated with the core thruster model (saturation, exact
rotor lag, thruster_forces) and the mock vehicle's noise, so these tests do not depend on the mock
vehicle; the last test runs the two nodes together. Latencies are in sim time, judged at the
stamp of the sample on which the monitor isolated the fault (its log line `thruster faults at
<stamp> s`): the detector's latency. The report's arrival is checked too, but its lag behind the
vehicle's clock on a loaded machine is the executors', not the detector's.
"""

from collections.abc import Callable
import math
import re
import threading
from typing import Any

from auv_fault_recovery import conversions
from auv_fault_recovery.core.estimation import DetectorConfig
from auv_fault_recovery.core.model import dynamics, FaultState, load_default_vehicle
from auv_fault_recovery.core.sim import saturate, thruster_forces
from node_process import get_parameter, NodeProcess, set_parameters
import numpy as np
import pytest
from repo_paths import REPO_ROOT
import yaml

NODE = 'fault_monitor_node'
VEHICLE = load_default_vehicle()
N = VEHICLE.thruster_count
DT = 0.02                   # s of sim time per step: the mock vehicle's 50 Hz
TICK_S = 0.005              # wall s per step: 4x real time
THRUST_NOISE = 1.0          # N, the mock vehicle's default thrust_noise_std
COMMAND_NOISE = 0.02        # the mock vehicle's default command_noise_std
LATENCY_TARGET_S = 0.5      # sim s, issue #5
STARTUP_TIMEOUT_S = 30.0
WAIT_S = 30.0               # wall-time bound of every wait on a condition


@pytest.fixture
def start(start_in_namespace) -> Callable[..., NodeProcess]:
    """Return conftest's start_in_namespace with the monitor as the default node."""
    def run(node: str = NODE, own_clock: bool = False, **params: Any) -> NodeProcess:
        return start_in_namespace(node, own_clock, **params)
    return run


def smooth_commands(seed: int, low: float = 0.2) -> Callable[[float], np.ndarray]:
    """Return c(t): every thruster between `low` and its limit, smoothly, with a fixed sign."""
    rng = np.random.default_rng(seed)
    sign = rng.choice([-1.0, 1.0], N)
    limit = np.where(sign > 0, VEHICLE.command_max, -VEHICLE.command_min)
    omega = rng.uniform(0.5, 1.5, N)
    phase = rng.uniform(0.0, 2.0 * math.pi, N)

    def command(t: float) -> np.ndarray:
        return sign * (low + (limit - low) * (0.5 + 0.5 * np.sin(omega * t + phase)))
    return command


def wandering_commands(seed: int) -> Callable[[float], np.ndarray]:
    """Return c(t) over the whole range: sums of sines through zero plus steps every few s."""
    rng = np.random.default_rng(seed)
    omega = rng.uniform(0.1, 2.0, (3, N))
    phase = rng.uniform(0.0, 2.0 * math.pi, (3, N))
    steps = rng.uniform(-1.0, 1.0, (100, N))

    def command(t: float) -> np.ndarray:
        waves = np.sum(np.sin(omega * t + phase), axis=0) / 3.0
        return 0.6 * waves + 0.5 * steps[int(t // 3.0) % len(steps)]
    return command


class SyntheticVehicle:
    """
    /clock and thruster_state from the core thruster model.

    One sim step per tick of a wall timer of the probe's node, in the mock vehicle's order:
    /clock, then thruster_state stamped with the step's sim time (the noisy commands after
    saturation, the measured thrust). Also records the `thruster_faults` messages with the sim
    time at which each arrived.
    """

    def __init__(self, probe, namespace: str, command: Callable[[float], np.ndarray],
                 seed: int = 0) -> None:
        from rclpy.qos import qos_profile_sensor_data
        from rclpy.qos import QoSProfile
        from rclpy.qos import ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        self.probe = probe
        self.namespace = namespace
        self._command = command
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._rotors = np.zeros(N)
        self._gain = dynamics.rotor_lag_gain(DT, VEHICLE.thruster_time_constant)
        self._steps = 0
        self._running = False
        self._fault = FaultState.healthy(N)
        self._fault_time = math.inf
        self.faults: list[tuple[float, FaultState]] = []
        node = probe.node
        self._clock_msg = Clock
        self.clock_pub = node.create_publisher(
            Clock, '/clock', QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
        self.state_pub = node.create_publisher(
            JointState, f'{namespace}/thruster_state', qos_profile_sensor_data)
        node.create_subscription(Float64MultiArray, f'{namespace}/thruster_faults',
                                 self._on_faults, latched_qos())
        self._timer = node.create_timer(TICK_S, self._tick)

    @property
    def sim_time(self) -> float:
        with self._lock:
            return self._steps * DT

    def connected(self) -> bool:
        """Return True once the monitor subscribes to both inputs and its first report is in."""
        node = self.probe.node
        return node.count_subscribers(f'{self.namespace}/thruster_state') >= 1 and \
            bool(self.faults)

    def start(self) -> None:
        assert self.probe.wait_for(self.connected, WAIT_S), 'the monitor is not connected'
        with self._lock:
            self._running = True

    def stop(self) -> None:
        with self._lock:
            self._running = False

    def inject(self, fault: FaultState, at: float) -> None:
        """Make `fault` the truth from sim time `at` on."""
        with self._lock:
            self._fault, self._fault_time = fault, at

    def wait_until(self, sim_time: float) -> bool:
        return self.probe.wait_for(lambda: self.sim_time >= sim_time, WAIT_S)

    def reports(self) -> list:
        with self.probe.condition:
            return list(self.faults)

    def wait_for_report(self, predicate: Callable[[FaultState], bool]) -> tuple | None:
        """Wait for a report satisfying predicate; return (sim time, faults) or None."""
        def found() -> tuple | None:
            return next(((t, f) for t, f in self.faults if predicate(f)), None)
        with self.probe.condition:
            self.probe.condition.wait_for(lambda: found() is not None, WAIT_S)
            return found()

    def _on_faults(self, msg) -> None:
        faults = conversions.fault_state_from_msg(msg, N)
        with self.probe.condition:
            self.faults.append((self.sim_time, faults))
            self.probe.condition.notify_all()

    def _tick(self) -> None:
        with self._lock:
            if not self._running:
                return
            t = self._steps * DT
            fault = self._fault if t >= self._fault_time else FaultState.healthy(N)
            noisy = self._command(t) + self._rng.normal(0.0, COMMAND_NOISE, N)
            sent = np.clip(noisy, VEHICLE.command_min, VEHICLE.command_max)
            self._rotors = self._rotors + self._gain * (saturate(VEHICLE, fault, noisy) -
                                                        self._rotors)
            thrust = thruster_forces(VEHICLE, fault, self._rotors) + \
                self._rng.normal(0.0, THRUST_NOISE, N)
            self._steps += 1
            nanoseconds = int(round(self._steps * DT * 1e9))
        clock = self._clock_msg()
        clock.clock.sec, clock.clock.nanosec = divmod(nanoseconds, 1_000_000_000)
        self.clock_pub.publish(clock)
        self.state_pub.publish(conversions.thruster_state_msg(
            clock.clock, VEHICLE.thruster_names, sent, thrust))


def latched_qos():
    from rclpy.qos import DurabilityPolicy
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy

    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def diagnostics_inbox(probe):
    from diagnostic_msgs.msg import DiagnosticArray

    return probe.subscribe('/diagnostics', DiagnosticArray)


def ours(arrays: list) -> list:
    """Return the diagnostic arrays of a fault monitor (one status per thruster)."""
    return [a for a in arrays if a.status and f'/{NODE}: thruster ' in a.status[0].name]


def wait_until_monitoring(inbox) -> bool:
    """
    Wait for diagnostics showing that the monitor predicts thrust from samples it gets.

    Discovery can take seconds under load; a fault injected before the samples flow would be
    found late for reasons that have nothing to do with the detector.
    """
    def monitoring(arrays: list) -> bool:
        return any(float(kv.value) != 0.0 for a in ours(arrays) for s in a.status
                   for kv in s.values if kv.key == 'expected_thrust')
    return inbox.wait_for(monitoring, WAIT_S)


ISOLATION_LOG = re.compile(r'thruster faults at ([0-9.]+) s: (.+)')


def isolated_at(probe, monitor: NodeProcess) -> float | None:
    """Wait for the monitor's first isolation log line; return its sample time (stamp), s."""
    def first() -> re.Match | None:
        return ISOLATION_LOG.search(monitor.log())
    if not probe.wait_for(lambda: first() is not None, WAIT_S):
        return None
    return float(first().group(1))


def run_dead_thruster(probe, monitor: NodeProcess, thruster: int, seed: int) -> tuple:
    """Stream, kill `thruster` once monitored; return (driver, fault time, first report)."""
    inbox = diagnostics_inbox(probe)
    driver = SyntheticVehicle(probe, monitor.namespace, smooth_commands(seed), seed=seed)
    driver.start()
    assert driver.reports()[0][1].is_healthy, 'the first report must be all healthy'
    assert wait_until_monitoring(inbox), f'the monitor gets no samples:\n{monitor.log()}'
    # After settle_time_s: the detector takes no evidence just after its first sample.
    fault_time = driver.sim_time + DetectorConfig().settle_time_s + 0.5
    driver.inject(FaultState.with_dead(N, [thruster]), at=fault_time)
    report = driver.wait_for_report(lambda f: not f.is_healthy)
    assert report is not None, f'no fault reported:\n{monitor.log()}'
    return driver, fault_time, report


# --- Detection and isolation ----------------------------------------------------------------

@pytest.mark.parametrize('thruster', [0, 2, 4])
def test_dead_thruster_reported_within_half_a_second(start, probe, thruster: int) -> None:
    monitor = start(use_sim_time=True)
    driver, fault_time, (reported_at, faults) = run_dead_thruster(probe, monitor, thruster,
                                                                  seed=thruster)
    driver.stop()
    assert faults == FaultState.with_dead(N, [thruster]), \
        f'expected exactly {VEHICLE.thruster_names[thruster]} dead, got {faults}'
    isolated = isolated_at(probe, monitor)
    assert isolated is not None and fault_time < isolated <= fault_time + LATENCY_TARGET_S, (
        f'isolated at {isolated} s (report arrived at {reported_at:.2f} s) for a fault at '
        f'{fault_time:.2f} s\n{monitor.log()[-4000:]}')
    assert reported_at >= isolated
    assert monitor.stop() == 0


def test_nominal_stream_reports_no_fault(start, probe) -> None:
    monitor = start(use_sim_time=True)
    driver = SyntheticVehicle(probe, monitor.namespace, wandering_commands(seed=21), seed=21)
    driver.start()
    assert driver.wait_until(40.0)
    driver.stop()
    reports = driver.reports()
    assert reports and all(faults.is_healthy for _, faults in reports), reports
    assert 'thruster faults at' not in monitor.log()
    assert monitor.stop() == 0


def test_late_subscriber_gets_the_last_fault(start, probe) -> None:
    from std_msgs.msg import Float64MultiArray

    monitor = start(use_sim_time=True)
    driver, _, (_, faults) = run_dead_thruster(probe, monitor, thruster=1, seed=5)
    driver.stop()
    late = probe.subscribe(monitor.topic('thruster_faults'), Float64MultiArray, latched_qos())
    assert late.wait_for_count(1, WAIT_S), 'a late subscriber got nothing'
    assert conversions.fault_state_from_msg(late.snapshot()[-1], N) == faults
    assert faults == FaultState.with_dead(N, [1])


# --- Robustness -----------------------------------------------------------------------------

def test_malformed_input_is_ignored_and_the_node_lives_on(start, probe) -> None:
    from builtin_interfaces.msg import Time

    monitor = start(use_sim_time=True)
    inbox = diagnostics_inbox(probe)
    driver = SyntheticVehicle(probe, monitor.namespace, smooth_commands(seed=8), seed=8)
    driver.start()
    assert wait_until_monitoring(inbox)
    names = VEHICLE.thruster_names
    stamp = Time(sec=1)
    bad = [conversions.thruster_state_msg(stamp, names, [0.1] * (N - 1), [1.0] * N),
           conversions.thruster_state_msg(stamp, names, [math.nan] * N, [1.0] * N),
           conversions.thruster_state_msg(stamp, names, [0.1] * N, [math.inf] * N),
           conversions.thruster_state_msg(stamp, names[:-1] + ('rudder',), [0.1] * N,
                                          [1.0] * N),
           conversions.thruster_state_msg(Time(), names, [0.1] * N, [1.0] * N)]
    for msg in bad * 5:
        driver.state_pub.publish(msg)
    driver.inject(FaultState.with_dead(N, [3]), at=driver.sim_time + 1.0)
    report = driver.wait_for_report(lambda f: not f.is_healthy)
    driver.stop()
    assert report is not None and report[1] == FaultState.with_dead(N, [3])
    assert monitor.proc.poll() is None
    assert probe.wait_for_node(monitor.name, STARTUP_TIMEOUT_S)
    log = monitor.log()
    assert 'thruster_state: message ignored' in log
    assert monitor.stop() == 0


def test_diagnostics_one_status_per_thruster(start, probe) -> None:
    from diagnostic_msgs.msg import DiagnosticStatus

    monitor = start(use_sim_time=True)
    prefix = f'{monitor.name}: thruster '        # the fully qualified name: /<ns>/fault_...
    inbox = diagnostics_inbox(probe)
    driver, _, _ = run_dead_thruster(probe, monitor, thruster=0, seed=9)
    assert inbox.wait_for(
        lambda msgs: any(m.status[0].level == DiagnosticStatus.ERROR for m in ours(msgs)),
        WAIT_S), 'no diagnostics reporting the dead thruster'
    driver.stop()
    arrays = ours(inbox.snapshot())
    for array in arrays:
        assert [s.name for s in array.status] == [prefix + n for n in VEHICLE.thruster_names]
        assert [s.hardware_id for s in array.status] == [
            f'{monitor.namespace.strip("/")}/{VEHICLE.name}/{n}' for n in VEHICLE.thruster_names]
        for status in array.status:
            keys = {kv.key for kv in status.values}
            assert {'residual', 'threshold', 'efficiency', 'detector_state'} <= keys
    last = arrays[-1].status
    assert last[0].level == DiagnosticStatus.ERROR and last[0].message == 'dead'
    assert all(s.level == DiagnosticStatus.OK and s.message == 'healthy' for s in last[1:])
    assert all(s.level == DiagnosticStatus.OK for s in arrays[0].status)
    assert monitor.stop() == 0


def test_a_thruster_without_evidence_is_not_verified_not_ok(start, probe) -> None:
    """The sway thruster idle: WARN 'not verified' with the time; commanded again: OK."""
    from diagnostic_msgs.msg import DiagnosticStatus

    monitor = start(use_sim_time=True, verification_timeout_s=1.0)
    inbox = diagnostics_inbox(probe)
    moving = smooth_commands(seed=10)
    sway_idle_until = [math.inf]

    def command(t: float) -> np.ndarray:
        c = moving(t)
        if t < sway_idle_until[0]:
            c[4] = 0.0
        return c

    driver = SyntheticVehicle(probe, monitor.namespace, command, seed=10)
    driver.start()

    def sway(array) -> Any:
        return array.status[4]

    def not_verified(arrays: list) -> bool:
        return any(sway(a).level == DiagnosticStatus.WARN for a in ours(arrays))
    assert inbox.wait_for(not_verified, WAIT_S), f'sway never WARN:\n{monitor.log()}'
    array = next(a for a in ours(inbox.snapshot()) if sway(a).level == DiagnosticStatus.WARN)
    assert sway(array).message.startswith('not verified')
    since = {kv.key: kv.value for kv in sway(array).values}['since_evidence_s']
    assert float(since) > 1.0
    assert all(s.level == DiagnosticStatus.OK for s in array.status[:4])
    count = len(inbox.snapshot())
    sway_idle_until[0] = driver.sim_time     # sway commanded from now on
    assert inbox.wait_for(lambda arrays: any(
        sway(a).level == DiagnosticStatus.OK for a in ours(arrays[count:])), WAIT_S)
    driver.stop()
    assert driver.reports()[-1][1].is_healthy
    [rejected] = set_parameters(probe, monitor.name, verification_timeout_s=0.0)
    assert not rejected.successful
    assert monitor.stop() == 0


def test_stamps_on_another_clock_are_warned_about_once(start, probe) -> None:
    """Wall time (use_sim_time false) against sim-time stamps: one warning saying what to set."""
    monitor = start(use_sim_time=False)
    inbox = diagnostics_inbox(probe)
    driver = SyntheticVehicle(probe, monitor.namespace, smooth_commands(3), seed=3)
    driver.start()
    warning = 'thruster_state stamps ('
    assert probe.wait_for(lambda: warning in monitor.log(), WAIT_S), monitor.log()
    assert 'set use_sim_time true' in monitor.log()
    # Samples are still taken (a stamp behind the clock is no stamp from the future), and
    # more keep coming after the warning: two more diagnostics periods of them.
    assert wait_until_monitoring(inbox), monitor.log()
    count = len(ours(inbox.snapshot()))
    assert inbox.wait_for(lambda msgs: len(ours(msgs)) >= count + 2, WAIT_S)
    driver.stop()
    assert monitor.log().count(warning) == 1, monitor.log()
    assert monitor.stop() == 0


def test_parameters_validated_in_range_and_applied(start, probe) -> None:
    monitor = start(use_sim_time=True)
    [rejected] = set_parameters(probe, monitor.name, residual_threshold=2.0)
    assert not rejected.successful and rejected.reason
    [accepted] = set_parameters(probe, monitor.name, residual_threshold=0.05)
    assert accepted.successful, accepted.reason
    assert get_parameter(probe, monitor.name, 'residual_threshold') == 0.05
    [read_only] = set_parameters(probe, monitor.name, vehicle_config='/nonexistent.yaml')
    assert not read_only.successful
    assert 'residual_threshold=0.05' in monitor.log()
    assert probe.wait_for_node(monitor.name, STARTUP_TIMEOUT_S)
    assert monitor.stop() == 0


def test_the_feedback_noise_comes_from_the_vehicle_file_or_the_parameter(
        start, probe, tmp_path) -> None:
    """The vehicle file's noise unless the parameter sets one; bad values refused with a reason."""
    girona = (REPO_ROOT / 'config' / 'girona500.yaml').read_text()
    vehicle_file = tmp_path / 'girona_noisy_feedback.yaml'
    vehicle_file.write_text(girona + '\nthrust_feedback_noise_std: 0.5\n')
    monitor = start(use_sim_time=True, vehicle_config=str(vehicle_file))
    assert probe.wait_for(lambda: 'thrust-feedback noise 0.5 N (the vehicle file)'
                          in monitor.log(), WAIT_S), monitor.log()
    for name, bad in (('thrust_feedback_noise_std', -2.0), ('thrust_feedback_noise_std', 2e3),
                      ('noise_sigmas', -0.5), ('noise_sigmas', 25.0)):
        [rejected] = set_parameters(probe, monitor.name, **{name: bad})
        assert not rejected.successful and name in rejected.reason, (name, bad)
    [accepted] = set_parameters(probe, monitor.name, thrust_feedback_noise_std=2.0)
    assert accepted.successful, accepted.reason
    assert 'thrust-feedback noise 2 N (thrust_feedback_noise_std)' in monitor.log()
    [back] = set_parameters(probe, monitor.name, thrust_feedback_noise_std=-1.0)
    assert back.successful, back.reason
    assert monitor.log().count('thrust-feedback noise 0.5 N (the vehicle file)') == 2
    assert monitor.stop() == 0


def test_sigint_exits_with_code_zero_while_busy(start, probe) -> None:
    monitor = start(use_sim_time=True)
    driver = SyntheticVehicle(probe, monitor.namespace, wandering_commands(seed=4), seed=4)
    driver.start()
    assert driver.wait_until(2.0)
    assert monitor.stop() == 0
    driver.stop()
    assert probe.wait_for_node_gone(monitor.name, STARTUP_TIMEOUT_S)


def test_params_file_has_the_core_defaults() -> None:
    """config/fault_monitor.yaml lists every parameter, as floats, at DetectorConfig's values."""
    data = yaml.safe_load((REPO_ROOT / 'config' / 'fault_monitor.yaml').read_text())
    params = data['/**']['ros__parameters']      # keyed /**: applies under any namespace
    defaults = DetectorConfig()
    detector_keys = set(params) - {'use_sim_time', 'vehicle_config', 'diagnostics_period_s',
                                   'verification_timeout_s'}
    assert detector_keys == set(defaults.__dataclass_fields__)
    for name in detector_keys:
        assert isinstance(params[name], float), f'{name} must be written as a float'
        assert params[name] == getattr(defaults, name), name
    assert params['vehicle_config'] == '' and params['diagnostics_period_s'] == 1.0
    assert params['use_sim_time'] is True        # on the mock vehicle's clock
    assert params['verification_timeout_s'] == 5.0


# --- End to end with the mock vehicle --------------------------------------------------------

def test_dead_thruster_injected_in_the_mock_vehicle_is_reported(start, probe) -> None:
    """The mock flies toward a far goal; surge_port is killed through its parameter service."""
    from rosgraph_msgs.msg import Clock

    diagnostics = diagnostics_inbox(probe)
    # The latency is judged at the stamp of the isolating sample: a burst after an executor
    # lag is timed as the samples were taken (timed by their arrival, a full-suite run at 4x
    # saw 1.84 s, issue #12). 2x real time keeps the monitor's queue short on a loaded machine.
    vehicle = start('mock_vehicle_node', real_time_factor=2.0, publish_clock=True,
                    goal_x=100.0)
    clock = probe.subscribe(vehicle.topic('clock'), Clock)   # the mock's, in its namespace
    monitor = start(use_sim_time=True, own_clock=True)
    reports: list = []

    def sim_now() -> float:
        msgs = clock.messages
        return msgs[-1].clock.sec + msgs[-1].clock.nanosec * 1e-9 if msgs else 0.0

    def on_faults(msg) -> None:
        with probe.condition:
            reports.append((sim_now(), conversions.fault_state_from_msg(msg, N)))
            probe.condition.notify_all()

    from std_msgs.msg import Float64MultiArray
    probe.node.create_subscription(Float64MultiArray, monitor.topic('thruster_faults'),
                                   on_faults, latched_qos())
    assert probe.wait_for(lambda: bool(reports), WAIT_S)
    assert wait_until_monitoring(diagnostics), f'the monitor gets no samples:\n{monitor.log()}'
    fault_time = math.ceil(sim_now()) + 2.0
    [result] = set_parameters(probe, vehicle.name, atomically=True, fault_thruster=0,
                              fault_type='dead', fault_start_time=fault_time)
    assert result.successful, result.reason
    assert probe.wait_for(lambda: any(not f.is_healthy for _, f in reports), WAIT_S), \
        f'no fault reported:\n{monitor.log()}\n{vehicle.log()}'
    reported_at, faults = next((t, f) for t, f in reports if not f.is_healthy)
    assert faults == FaultState.with_dead(N, [0]), faults
    isolated = isolated_at(probe, monitor)
    assert isolated is not None and fault_time < isolated <= fault_time + LATENCY_TARGET_S, (
        f'isolated at {isolated} s (report arrived at {reported_at:.2f} s) for a fault at '
        f'{fault_time:.2f} s\n'
        f'{monitor.log()[-4000:]}\n{vehicle.log()[-4000:]}')
    assert monitor.stop() == 0
    assert vehicle.stop() == 0
