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
The recovery demo (`make demo`): a surge thruster dies on the way to a goal; the vehicle recovers.

Three processes, one per node (their console scripts beside this interpreter, else
`python -m`), on loopback DDS in a ROS domain of their own (ros_env.isolated_ros_env):
mock_vehicle_node (the vehicle, its nominal controller, the clock source at --rtf times real
time), fault_monitor_node and recovery_node (both on sim time). The demo itself is a fourth
process with one rclpy node that publishes the goal, breaks the thruster through the mock
vehicle's parameter service, and records odometry, faults, the recovery status and the plan.

Default scenario (the paper's): the vehicle starts at (0, 0, 5) m NED heading north; the goal is
(5, 0) m at the same depth. The goal is sent once the clock runs steadily (mission time 0); the
nominal controller cruises at 0.5 m/s, and at mission time 4.5 s (sim), about 3.0 m short of the
goal, surge_port (thruster 0) goes dead (fault_start_time, set with the fault through
AsyncParameterClient). The fault monitor isolates it, the recovery node holds (zero horizontal
thrust, depth hold) while it plans from the state predicted for the plan start, then flies the
selected policy for the horizon T (60 s) and reports done. On its defaults the recovery node
replans, warm-started, whenever the vehicle leaves the predicted path by replan_deviation_m
(0.1 m) or the running plan is predicted to end more than replan_end_error_m (0.1 m) from the
goal; --recovery-param replan_deviation_m=0 --recovery-param replan_end_error_m=0 gives the
paper's single open-loop plan. The
vehicle coasts on during the hold, so the plan starts closer to the goal (the summary says how
close); the hold lasts (deadline_s + start_margin_s) of wall time, i.e. that
times --rtf of sim time.

Success: status done and the final distance to the goal (mean odometry position over the last
0.5 s sim before the end of the recovery) within REACH_TOLERANCE_M = 0.2 m, the predecessors'
success radius. The last printed line is always
  RESULT reached=<true|false> final_error_m=<m> detect_s=<s> plan_s=<s> selected=<rank>
and the exit code is 0 only when reached is true.

The report (demo_report.py) goes to --output, default results/demo-<date>-<time>.
"""

import argparse
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time
import traceback
from typing import Any

from auv_fault_recovery.core.faults import describe_faults
from auv_fault_recovery.ros_env import isolated_ros_env

NODES = ('fault_monitor_node', 'recovery_node', 'mock_vehicle_node')
START = (0.0, 0.0, 5.0)                 # m, world NED: the origin at 5 m depth, heading north
DEFAULT_GOAL = (5.0, 0.0)               # m north, east: 3.0 m left at the default fault time
DEFAULT_FAULT_TIME_S = 4.5              # mission (sim) time of the fault
DEFAULT_RTF = 4.0                       # sim s per wall s: reliable on 2 busy cores
REACH_TOLERANCE_M = 0.2                 # success radius [ICRA14, shared/REFERENCE.md]
FINAL_WINDOW_S = 0.5                    # sim s of odometry averaged for the final error
FAULT_TYPES = ('dead', 'partial', 'stuck', 'inverted')
STARTUP_TIMEOUT_S = 120.0               # wall: interpreters, imports, numba cache, discovery
STEADY_CLOCK_S = 2.0                    # wall s of clock at the wanted rate before the goal
STEADY_TIMEOUT_S = 30.0
DETECT_TIMEOUT_S = 10.0                 # sim s after the fault
SHUTDOWN_TIMEOUT_S = 20.0
REFRESH_S = 0.25                        # progress line refresh, wall
PLAIN_PERIOD_S = 2.0                    # period of plain progress lines when not on a TTY


# Command line -----------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    """Return the demo's argument parser (`recovery_demo --help`)."""
    parser = argparse.ArgumentParser(
        prog='recovery_demo',
        description='Closed-loop thruster-fault recovery demo on loopback ROS 2: nominal drive '
                    'toward the goal, a thruster fault, detection, planning, recovery, report.',
        epilog="make demo ARGS='--goal 4 1 --alpha 0.25' passes options through make.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument('--thruster', default='0',
                        help='failing thruster: index or name (0 surge_port, 1 surge_starboard, '
                             '2 heave_bow, 3 heave_stern, 4 sway)')
    parser.add_argument('--fault', default='dead', choices=FAULT_TYPES, help='fault type')
    parser.add_argument('--fault-value', type=float, default=0.0,
                        help='partial: remaining efficiency in [0, 1]; stuck: the command')
    parser.add_argument('--fault-time', type=float, default=DEFAULT_FAULT_TIME_S,
                        help='sim seconds after the goal is sent at which the thruster fails')
    parser.add_argument('--goal', type=float, nargs=2, default=list(DEFAULT_GOAL),
                        metavar=('X', 'Y'),
                        help='goal north, east in m (world NED; start at the origin, depth '
                             f'{START[2]:g} m)')
    parser.add_argument('--alpha', type=float, default=None,
                        help="eq. (6) weight of R against C (default: the node's, 0.5)")
    parser.add_argument('--deadline', type=float, default=None,
                        help="recovery_node deadline_s, the search's wall-clock budget "
                             "(default: the node's, 0.8 s)")
    parser.add_argument('--seed', type=int, default=0,
                        help='seed of the search, the robustness noise and the mock vehicle')
    parser.add_argument('--noise', type=float, default=None,
                        help="mock vehicle command noise sigma (default: the node's, 0.02)")
    parser.add_argument('--planner-noise', type=float, default=None,
                        help='noise_std of the noisy runs of the recovery node (default: '
                             "the node's, 0.05)")
    parser.add_argument('--rtf', type=float, default=DEFAULT_RTF,
                        help='real-time factor of the mock vehicle (sim s per wall s)')
    parser.add_argument('--output', type=Path, default=None,
                        help='report folder (default results/demo-<date>-<time>)')
    parser.add_argument('--no-report', action='store_true',
                        help='skip the figures and the comparison (results.json is written)')
    parser.add_argument('--timeout', type=float, default=None,
                        help='wall-clock limit of the run after start-up, s (default: 3 x the '
                             'expected duration + 60)')
    parser.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1),
                        help="processes for the comparison's nominal-controller runs")
    parser.add_argument('--recovery-param', action='append', default=[], metavar='NAME=VALUE',
                        help='extra recovery_node parameter (repeatable), e.g. deadline_s=1.5')
    parser.add_argument('--mock-param', action='append', default=[], metavar='NAME=VALUE',
                        help='extra mock_vehicle_node parameter (repeatable), e.g. '
                             'damping_scale=1.2')
    parser.add_argument('--monitor-param', action='append', default=[], metavar='NAME=VALUE',
                        help='extra fault_monitor_node parameter (repeatable)')
    return parser


def parse_args(argv: list[str] | None, thruster_names: tuple) -> argparse.Namespace:
    """Parse and check the options; the thruster becomes an index (args.thruster_index)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.thruster in thruster_names:
        args.thruster_index = thruster_names.index(args.thruster)
    else:
        try:
            args.thruster_index = int(args.thruster)
        except ValueError:
            parser.error(f'--thruster must be an index or one of {thruster_names}')
        if not 0 <= args.thruster_index < len(thruster_names):
            parser.error(f'--thruster must be in 0..{len(thruster_names) - 1}')
    if args.fault == 'partial' and not 0.0 <= args.fault_value <= 1.0:
        parser.error('--fault partial needs --fault-value in [0, 1]')
    if not (args.fault_time > 0.0 and math.isfinite(args.fault_time)):
        parser.error('--fault-time must be > 0')
    if not all(math.isfinite(v) for v in args.goal):
        parser.error('--goal must be finite')
    if args.alpha is not None and not 0.0 <= args.alpha <= 1.0:
        parser.error('--alpha must be in [0, 1]')
    if args.deadline is not None and not 0.05 <= args.deadline <= 600.0:
        parser.error('--deadline must be in [0.05, 600] s')
    if not 0.01 <= args.rtf <= 100.0:
        parser.error('--rtf must be in [0.01, 100]')
    for name in ('noise', 'planner_noise'):
        value = getattr(args, name)
        if value is not None and not (0.0 <= value <= 1.0):
            parser.error(f'--{name.replace("_", "-")} must be in [0, 1]')
    if args.jobs < 1:
        parser.error('--jobs must be >= 1')
    for option in ('recovery_param', 'mock_param', 'monitor_param'):
        for item in getattr(args, option):
            if '=' not in item or not item.split('=', 1)[0]:
                parser.error(f'--{option.replace("_", "-")} takes NAME=VALUE, got {item!r}')
    return args


def _float(value: float) -> str:
    """Return a ROS -p value that parses as a double (never as an integer)."""
    return repr(float(value))


def node_arguments(args: argparse.Namespace) -> dict:
    """Return the --ros-args parameter list of each node for these options."""
    mock = {'real_time_factor': _float(args.rtf), 'initial_x': _float(START[0]),
            'initial_y': _float(START[1]), 'initial_z': _float(START[2]),
            'seed': str(args.seed)}
    if args.noise is not None:
        mock['command_noise_std'] = _float(args.noise)
    recovery = {'use_sim_time': 'true', 'seed': str(args.seed)}
    if args.deadline is not None:
        recovery['deadline_s'] = _float(args.deadline)
    if args.alpha is not None:
        recovery['alpha'] = _float(args.alpha)
    if args.planner_noise is not None:
        recovery['noise_std'] = _float(args.planner_noise)
    monitor = {'use_sim_time': 'true'}
    for target, extra in ((mock, args.mock_param), (recovery, args.recovery_param),
                          (monitor, args.monitor_param)):
        for item in extra:
            name, value = item.split('=', 1)
            target[name.strip()] = value.strip()
    return {'mock_vehicle_node': mock, 'recovery_node': recovery, 'fault_monitor_node': monitor}


def node_command(name: str, parameters: dict) -> list:
    """Return the command line of a node: its console script (or python -m) and --ros-args."""
    script = Path(sys.executable).parent / name
    if script.is_file():
        command = [str(script)]
    else:
        command = [sys.executable, '-m', f'auv_fault_recovery.{name}']
    ros_args = []
    for key, value in parameters.items():
        ros_args += ['-p', f'{key}:={value}']
    return command + (['--ros-args', *ros_args] if ros_args else [])


# The observer node ------------------------------------------------------------------------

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
        self.odometry: list = []        # (sim s, x, y, z, u, v) position NED, body velocity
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
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        p = msg.pose.pose.position
        v = msg.twist.twist.linear
        wall = time.monotonic()
        with self.condition:
            self.odometry.append((stamp, p.x, p.y, p.z, v.x, v.y))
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


# Processes --------------------------------------------------------------------------------

def start_nodes(arguments: dict, log_dir: Path) -> dict:
    """Start every node with its parameters; stdout and stderr go to log_dir/<node>.log."""
    log_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    env.setdefault('ROS_LOG_DIR', str(log_dir / 'ros'))
    env['PYTHONUNBUFFERED'] = '1'
    processes = {}
    for name in NODES:
        log = open(log_dir / f'{name}.log', 'w')
        try:
            processes[name] = subprocess.Popen(node_command(name, arguments[name]), env=env,
                                               stdout=log, stderr=subprocess.STDOUT,
                                               stdin=subprocess.DEVNULL)
        finally:
            log.close()
    return processes


def stop_nodes(processes: dict) -> dict:
    """SIGINT every node; return its exit code (None where it had to be killed)."""
    for process in processes.values():
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
    codes = {}
    for name, process in processes.items():
        try:
            codes[name] = process.wait(timeout=SHUTDOWN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
            codes[name] = None
    return codes


# Progress ---------------------------------------------------------------------------------

class Progress:
    """One live progress line: rewritten in place on a TTY, plain periodic lines otherwise."""

    def __init__(self, stream=None) -> None:
        self.stream = stream or sys.stdout
        self.tty = self.stream.isatty()
        self._width = 0
        self._last_phase = None
        self._last_print = -math.inf

    def update(self, text: str, phase: str) -> None:
        """Show text; phase is the state without the changing numbers."""
        now = time.monotonic()
        if self.tty:
            self.stream.write('\r' + text.ljust(self._width))
            self._width = max(self._width, len(text))
            self.stream.flush()
        elif phase != self._last_phase or now - self._last_print >= PLAIN_PERIOD_S:
            self.stream.write(text + '\n')
            self.stream.flush()
            self._last_print = now
        self._last_phase = phase

    def end(self) -> None:
        """Finish the line (a TTY keeps the last state on screen)."""
        if self.tty and self._width:
            self.stream.write('\n')
            self.stream.flush()
        self._width = 0


def progress_text(sim: float, mission_start: float, status: dict | None, detected,
                  names: tuple, distance: float, horizon: float) -> tuple:
    """Return (line, phase) for the progress display."""
    state = (status or {}).get('state', 'idle')
    if state == 'planning':
        generation = status.get('generation')
        best = status.get('best_cost')
        label = 'planning' + (f' gen {generation}' if generation is not None else '') + \
            (f' best J {best:.2f}' if isinstance(best, (int, float)) else '')
        phase = 'planning'
    elif state == 'executing':
        t = status.get('plan_time_s')
        if isinstance(t, (int, float)) and t < 0:
            label = f'executing in {-t:.1f} s (hold)'
        elif isinstance(t, (int, float)):
            label = f'executing t={t:.1f}/{horizon:.0f} s'
        else:
            label = 'executing'
        phase = 'executing'
    elif state in ('done', 'failed', 'waiting'):
        label = state + (f': {status.get("reason")}' if state != 'done' else '')
        phase = state
    elif detected is not None:
        label = f'fault detected ({describe_faults(detected, names)})'
        phase = 'detected'
    else:
        label = 'nominal'
        phase = 'nominal'
    mission = sim - mission_start if math.isfinite(mission_start) else math.nan
    line = (f'sim {sim:7.2f} s (mission {mission:6.2f} s) | {label[:60]:<44} | '
            f'distance {distance:6.3f} m')
    return line, phase


# The run ----------------------------------------------------------------------------------

def _final_error(odometry: list, end_s: float, goal: tuple) -> float:
    window = [row[1:3] for row in odometry if end_s - FINAL_WINDOW_S <= row[0] <= end_s]
    if not window:
        window = [row[1:3] for row in odometry[-5:]]
    if not window:
        return math.nan
    mean = [sum(v) / len(window) for v in zip(*window)]
    return math.hypot(mean[0] - goal[0], mean[1] - goal[1])


def _latest(store: list):
    return store[-1][2] if store else None


def run(args: argparse.Namespace, output: Path, vehicle) -> dict:
    """Run the scenario on the three nodes; return everything recorded and measured."""
    names = vehicle.thruster_names
    arguments = node_arguments(args)
    goal = (float(args.goal[0]), float(args.goal[1]), START[2])
    record: dict[str, Any] = {'node_arguments': arguments, 'goal': list(goal),
                              'start': list(START), 'failure': None}
    observer = Observer(vehicle.thruster_count)
    processes: dict = {}
    progress = Progress()
    wall_started = time.monotonic()
    try:
        processes = start_nodes(arguments, output / 'logs')
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        for name in NODES:
            if not observer.wait_ready(name, deadline, processes):
                codes = {n: p.poll() for n, p in processes.items()}
                record['failure'] = f'{name} did not come up (exit codes so far: {codes}); ' \
                    f'see {output / "logs"}'
                return record
        record['startup_wall_s'] = time.monotonic() - wall_started
        print(f'recovery_demo: nodes up after {record["startup_wall_s"]:.1f} s wall: '
              f'{", ".join(NODES)}', flush=True)
        for name, key in (('recovery_node', 'recovery_parameters'),
                          ('mock_vehicle_node', 'mock_parameters'),
                          ('fault_monitor_node', 'monitor_parameters')):
            record[key] = observer.get_parameters(name, observer.list_parameters(name))

        # The recovery node scales its plan lead by the clock rate it measures: let it settle.
        steady = observer.wait_for(
            lambda: observer.clock_rate(STEADY_CLOCK_S) >= 0.8 * args.rtf, STEADY_TIMEOUT_S)
        rate = observer.clock_rate(STEADY_CLOCK_S)
        record['clock_rate'] = rate
        if not steady:
            print(f'recovery_demo: warning: the clock runs at {rate:.2f}x, not the '
                  f'{args.rtf:g}x asked for (busy machine?)', flush=True)

        mission_start = observer.sim_time
        observer.publish_goal(goal)
        fault_time = mission_start + args.fault_time
        fault = {'fault_thruster': args.thruster_index, 'fault_type': args.fault,
                 'fault_value': float(args.fault_value), 'fault_start_time': fault_time}
        ok, reason = observer.set_parameters('mock_vehicle_node', fault)
        set_at = observer.sim_time
        record.update(mission_start_s=mission_start, fault_injected_s=fault_time,
                      fault_request=fault, fault_request_answered_s=set_at)
        if not ok:
            record['failure'] = f'the mock vehicle rejected the fault: {reason}'
            return record
        if set_at > fault_time:
            print(f'recovery_demo: warning: the fault request was answered at sim '
                  f'{set_at:.2f} s, after its start time {fault_time:.2f} s', flush=True)
        print(f'recovery_demo: goal ({goal[0]:g}, {goal[1]:g}, {goal[2]:g}) m NED sent at sim '
              f'{mission_start:.2f} s; {names[args.thruster_index]} {args.fault} at sim '
              f'{fault_time:.2f} s (mission {args.fault_time:g} s)', flush=True)

        horizon = float(record['recovery_parameters']['horizon_s'])
        lead = (float(record['recovery_parameters']['deadline_s']) +
                float(record['recovery_parameters']['start_margin_s']))
        expected_wall = (args.fault_time + horizon + 5.0) / args.rtf + lead + 10.0
        timeout = args.timeout if args.timeout is not None else 3.0 * expected_wall + 60.0
        run_deadline = time.monotonic() + timeout
        detected = None
        thruster = args.thruster_index

        def terminal() -> bool:
            status = _latest(observer.statuses)
            return status is not None and status.get('state') in ('done', 'failed') and \
                bool(observer.plans or status.get('state') == 'failed') and \
                observer.sim_time > fault_time

        while True:
            changed = len(observer.statuses) + len(observer.faults)
            observer.wait_for(lambda: terminal() or
                              len(observer.statuses) + len(observer.faults) != changed,
                              REFRESH_S)
            snap_sim = observer.sim_time
            if detected is None:
                for sim, wall, faults in list(observer.faults):
                    if faults.kind(thruster) != 'healthy' and sim >= fault_time - 1e-6:
                        detected = faults
                        record['fault_detected_s'] = sim
                        record['fault_detected_wall'] = wall
                        record['detected_faults'] = describe_faults(faults, names)
                        break
            status = _latest(observer.statuses)
            odometry = observer.odometry[-1] if observer.odometry else None
            distance = math.nan if odometry is None else math.hypot(
                odometry[1] - goal[0], odometry[2] - goal[1])
            line, _phase = progress_text(snap_sim, mission_start,
                                         status if detected is not None else None,
                                         detected, names, distance, horizon)
            progress.update(line, _phase)
            if terminal():
                if status.get('state') == 'failed':
                    record['failure'] = f'recovery_node failed: {status.get("reason")}'
                break
            if detected is None and snap_sim > fault_time + DETECT_TIMEOUT_S:
                record['failure'] = (
                    f'the fault monitor did not report {names[thruster]} within '
                    f'{DETECT_TIMEOUT_S:g} s sim of the fault. A thruster the nominal '
                    'controller hardly commands gives no evidence (the monitor guard): on the '
                    'default straight course that is the sway thruster; a goal off the '
                    'course needs it, e.g. --goal 4 2')
                break
            if time.monotonic() > run_deadline:
                record['failure'] = f'timeout after {timeout:.0f} s wall'
                break
            dead = [n for n, p in processes.items() if p.poll() is not None]
            if dead:
                record['failure'] = f'node process(es) exited early: {dead}; see the logs'
                break
        progress.end()
        record['run_wall_s'] = time.monotonic() - wall_started
    finally:
        progress.end()
        snapshot = observer.snapshot()
        record['exit_codes'] = stop_nodes(processes) if processes else {}
        observer.close()
    record.update(snapshot)
    return record


def analyse(record: dict, args: argparse.Namespace) -> dict:
    """Return the run's measurements: detection, planning, final error, success."""
    goal = record['goal']
    result: dict[str, Any] = {'reached': False, 'final_error_m': math.nan,
                              'detect_s': math.nan, 'plan_s': math.nan, 'selected': None}
    if 'fault_detected_s' in record:
        result['detect_s'] = record['fault_detected_s'] - record['fault_injected_s']
    statuses = [s for _, _, s in record.get('statuses', [])]
    final_status = statuses[-1] if statuses else {}
    result['final_state'] = final_status.get('state')
    result['final_reason'] = final_status.get('reason')
    from auv_fault_recovery.demo_report import recovery_plan
    chosen = recovery_plan(record)
    if chosen is not None:
        sim, wall, plan = chosen
        result['plans_received'] = len(record.get('plans', []))
        result['plan_s'] = float(plan.get('timings', {}).get('total_s', math.nan))
        result['selected'] = int(plan['selected_rank'])
        result['plan_start_s'] = float(plan['start_time_s'])
        result['plan_received_s'] = sim
        if 'fault_detected_wall' in record:
            result['detect_to_plan_wall_s'] = wall - record['fault_detected_wall']
        end_s = result['plan_start_s'] + float(plan['horizon_s'])
        # Replans (replan_deviation_m, replan_period_s) may extend the mission: its end is
        # the first 'done' after the plan.
        done = [s.get('time_s', sim_s) for sim_s, _, s in record.get('statuses', [])
                if s.get('state') == 'done' and sim_s >= sim]
        if done and isinstance(done[0], (int, float)):
            end_s = max(end_s, float(done[0]))
        result['plan_end_s'] = end_s
        odometry = record.get('odometry', [])
        result['final_error_m'] = _final_error(odometry, end_s, goal)
        start = plan['start_state']
        result['distance_at_plan_start_m'] = math.hypot(start[0] - goal[0], start[1] - goal[1])
        # How well the node predicted its start: odometry around the start against the plan.
        near_start = [row for row in odometry if abs(row[0] - result['plan_start_s']) <= 0.1]
        if near_start:
            mean = [sum(col) / len(near_start) for col in zip(*near_start)]
            result['start_position_error_m'] = math.hypot(mean[1] - start[0],
                                                          mean[2] - start[1])
            result['start_velocity_error_m_s'] = math.hypot(mean[4] - start[7],
                                                            mean[5] - start[8])
        result['predicted_final_error_m'] = plan.get('predicted_final_error_m')
    odometry = record.get('odometry', [])
    if odometry and 'fault_injected_s' in record:
        at = min(odometry, key=lambda row: abs(row[0] - record['fault_injected_s']))
        result['distance_at_fault_m'] = math.hypot(at[1] - goal[0], at[2] - goal[1])
    # Replanning (issue #7): how often, and why, from the recovery status messages.
    result['replans'] = max((int(s.get('replans') or 0) for s in statuses), default=0)
    reasons = []
    for status in statuses:
        reason = status.get('last_replan_reason')
        if reason and reason not in reasons:
            reasons.append(reason)
    result['replan_reasons'] = reasons
    modes = record.get('modes', [])
    result['stopped_episodes'] = sum(1 for _, mode in modes if mode == 'stopped')
    result['reached'] = bool(final_status.get('state') == 'done' and
                             record.get('failure') is None and
                             result['final_error_m'] <= REACH_TOLERANCE_M)
    return result


# Output -----------------------------------------------------------------------------------

def _num(value: Any, spec: str) -> str:
    if isinstance(value, (int, float)) and math.isfinite(value):
        return format(value, spec)
    return 'nan'


def result_line(result: dict) -> str:
    """Return the RESULT line (always the last line the demo prints)."""
    selected = result.get('selected')
    return (f'RESULT reached={"true" if result.get("reached") else "false"} '
            f'final_error_m={_num(result.get("final_error_m"), ".3f")} '
            f'detect_s={_num(result.get("detect_s"), ".3f")} '
            f'plan_s={_num(result.get("plan_s"), ".3f")} '
            f'selected={selected if selected is not None else "none"}')


def print_summary(record: dict, result: dict, args: argparse.Namespace, names: tuple,
                  analysis=None) -> None:
    """Print the summary of the run: detection, planning, tables, selection, outcome."""
    from auv_fault_recovery import demo_report as report

    print('\n== Summary')
    if record.get('failure'):
        print(f'failure: {record["failure"]}')
    thruster = names[args.thruster_index]
    fault = args.fault + (f' {args.fault_value:g}' if args.fault in ('partial', 'stuck') else '')
    print(f'scenario: start ({START[0]:g}, {START[1]:g}, {START[2]:g}) m NED heading north, '
          f'goal ({record["goal"][0]:g}, {record["goal"][1]:g}) m; {thruster} {fault} at '
          f'mission {args.fault_time:g} s (sim {_num(record.get("fault_injected_s"), ".2f")} s)'
          f', {_num(result.get("distance_at_fault_m"), ".2f")} m from the goal; real-time '
          f'factor {args.rtf:g} (measured {_num(record.get("clock_rate"), ".2f")})')
    reports = [(sim, f) for sim, _, f in record.get('faults', [])
               if sim >= record.get('fault_injected_s', math.inf) - 1e-6]
    print(f'fault detection: {_num(result["detect_s"], ".3f")} s (sim) from the injection to '
          f'{record.get("detected_faults", "no report")} on thruster_faults' +
          ('; reports: ' + '; '.join(f'{sim:.2f} s {describe_faults(f, names)}'
                                     for sim, f in reports) if len(reports) > 1 else ''))
    chosen = report.recovery_plan(record)
    if chosen is not None:
        plan = chosen[2]
        timings = plan.get('timings', {})
        deadline = record['recovery_parameters']['deadline_s']
        print(f'planning: {plan.get("generations")} DE generations in '
              f'{_num(timings.get("search_s"), ".3f")} s ({plan.get("stop_reason")}; '
              f'deadline_s {deadline:g}) + {_num(timings.get("noisy_s"), ".3f")} s noisy runs '
              f'= {_num(result["plan_s"], ".3f")} s wall; plan received '
              f'{_num(result.get("detect_to_plan_wall_s"), ".2f")} s wall after the detection, '
              f'starting at sim {result["plan_start_s"]:.2f} s '
              f'{result["distance_at_plan_start_m"]:.2f} m from the goal; the predicted start '
              f'was {_num(result.get("start_position_error_m"), ".3f")} m and '
              f'{_num(result.get("start_velocity_error_m_s"), ".3f")} m/s off the odometry')
        print(f'\ncandidates ({len(plan["candidates"])}; R, C and the shares over '
              f'{record["recovery_parameters"]["noise_runs"]} noisy runs at the planner\'s sigma '
              f'{record["recovery_parameters"]["noise_std"]:g}; t_eps: first time within '
              f'epsilon, T if never):')
        print(report.format_table(plan['candidates'], report.CANDIDATE_COLUMNS))
        print("\nalpha sweep (the analogue of the paper's Table I):")
        print(report.alpha_sweep_text(plan))
        errors = analysis.noiseless_errors if analysis is not None else None
        near = float(record['recovery_parameters']['near_m'])
        print(f'\nselected (alpha {plan.get("alpha")}): '
              f'{report.selection_reason(plan, errors, near)}')
        print(f'predicted (noiseless) final error of the selected plan: '
              f'{_num(result.get("predicted_final_error_m"), ".3f")} m')
        settings = record['recovery_parameters']
        print(f'replanning (replan_deviation_m {settings.get("replan_deviation_m")}, '
              f'replan_end_error_m {settings.get("replan_end_error_m")}, '
              f'replan_period_s {settings.get("replan_period_s")}): '
              f'{result.get("replans", 0)} replan(s)' +
              (': ' + '; '.join(result['replan_reasons']) if result.get('replan_reasons')
               else '') + f'; {result.get("plans_received", 1)} plan(s) received. The tables '
              'and the comparison are of the first plan, as the paper flies it.')
    if result.get('stopped_episodes'):
        print(f'note: the mock vehicle stopped {result["stopped_episodes"]} time(s) on stale '
              'setpoints (setpoint_timeout_s)')
    print(f'final distance to the goal: {_num(result["final_error_m"], ".3f")} m (mean '
          f'odometry over the last {FINAL_WINDOW_S:g} s of the recovery; tolerance '
          f'{REACH_TOLERANCE_M:g} m): {"reached" if result["reached"] else "NOT reached"}')


def default_output() -> Path:
    """Return results/demo-<date>-<time> under the current directory."""
    return Path('results') / time.strftime('demo-%Y%m%d-%H%M%S')


def report_run(record: dict, result: dict, args: argparse.Namespace, output: Path,
               names: tuple) -> None:
    """Analyse the plan, print the summary and the comparison, write the report files."""
    from auv_fault_recovery import demo_report as report
    started = time.monotonic()
    analysis = None
    try:
        analysis = report.analyse_plan(record, jobs=args.jobs, comparison=not args.no_report)
    except (ValueError, KeyError) as error:
        print(f'recovery_demo: no analysis of the plan: {error}', flush=True)
    print_summary(record, result, args, names, analysis)
    if analysis is not None and analysis.rows is not None:
        print(f'\ncomparison over the same {len(analysis.paths["de_top1"])} noisy runs (core '
              f'simulation from the plan start, command noise sigma '
              f'{analysis.comparison_noise_std:g}, {analysis.setup.horizon:g} s; time to '
              f'target = first time within {analysis.near:g} m, T if never):')
        print(report.format_table(analysis.rows, report.COMPARISON_COLUMNS))
        if math.isfinite(analysis.deviation):
            print(f'(the candidate table recomputed from the plan differs from the one the '
                  f'node published by at most {analysis.deviation:.1e})')
    files = report.write_report(output, record, result, vars(args), analysis,
                                figures=not args.no_report)
    print(f'\nreport ({time.monotonic() - started:.1f} s): {output}')
    for name in files:
        print(f'  {name}')


def main(argv: list[str] | None = None) -> int:
    """Run the demo; return 0 only when the vehicle reached the goal within the tolerance."""
    from auv_fault_recovery.core.vehicle import load_default_vehicle
    result: dict[str, Any] = {'reached': False}
    vehicle = load_default_vehicle()
    try:
        args = parse_args(sys.argv[1:] if argv is None else argv, vehicle.thruster_names)
    except SystemExit as stop:
        if stop.code:       # a usage error (argparse printed it): the RESULT line still ends
            print(result_line(result), flush=True)
        return int(stop.code or 0)
    output = (args.output or default_output()).resolve()
    output.mkdir(parents=True, exist_ok=True)
    complete = False
    try:
        with isolated_ros_env(keep_existing=True) as domain_id:
            print(f'recovery_demo: ROS_DOMAIN_ID={domain_id}, discovery LOCALHOST; output '
                  f'{output}', flush=True)
            record = run(args, output, vehicle)
            record['ros_domain_id'] = domain_id
        result = analyse(record, args)
        report_run(record, result, args, output, vehicle.thruster_names)
        complete = True
    except KeyboardInterrupt:
        print('\nrecovery_demo: interrupted', flush=True)
        result['reached'] = False
    except Exception:  # noqa: B902 - the RESULT line must still come last
        traceback.print_exc()
        print('recovery_demo: failed with the error above', flush=True)
    print(result_line(result), flush=True)
    return 0 if complete and result.get('reached') else 1


if __name__ == '__main__':
    sys.exit(main())
