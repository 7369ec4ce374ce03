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
Benchmark: a recovery node started fresh and its first fault; the planner's anytime curve.

Issue #29 item 6: the first plan on a thruster count not planned before waited for the kernels
to compile. Two parts, for each bundled vehicle (config/girona500.yaml, bluerov2_heavy.yaml).

Cold start (`--runs` fresh processes per vehicle): each run starts a recovery node in a process
of its own, so no kernel is compiled in it, under its own namespace on wall time (`-p
vehicle_config:=<file>`, default parameters). The process runs the console script's own main()
(node_main.recovery_node: autostart, configure compiles or loads the kernels, activate) with
two logs added before it starts: every numba overload a dispatcher gains (compiled, or loaded
from numba's on-disk cache) and every module imported, each with its time. numba's on-disk
cache is the one the node normally uses (the package's __pycache__ folders);
`--empty-cache-runs` more starts per vehicle (default 0; about a minute each), run first, get
an empty NUMBA_CACHE_DIR instead, so that they compile everything, as a fresh clone does (their
figures are printed apart, `_empty_cache`, and kept out of the p50s). A probe waits, with
timeouts and never a fixed sleep, for recovery/status to say lifecycle_state active (the
start-to-ready time; while it compiles the status says configuring), then sends odometry (20
Hz, at rest at (0, 0, 5) m heading north) and a goal 3 m ahead, waits for the status to say it
is ready for a fault, and publishes a dead horizontal thruster on thruster_faults as the fault
monitor does (run i kills the i-th horizontal thruster of the vehicle file, cyclically). Timed
from that publication: the first thruster_setpoints message (the hold), recovery/plan, and the
first setpoint of the plan (a non-zero command on a driven thruster: the hold commands 0
there). By design the plan starts deadline_s + start_margin_s (1.0 s) after the fault unless it
is late. Whatever numba loads or compiles, and whatever is imported, after the fault is listed:
it is what the warm-up missed.

Anytime curve (in this process, core only, warm kernels): the first horizontal thruster dead,
from rest at (0, 0, 5) m, the goal 3 m ahead, the node's default settings (the campaigns'
set-up). First the planner's search as plan_recovery runs it (the re-allocation seed, then
island DE on rollout_costs) without a deadline, up to `--generations` (the node's 600), for
`--seeds` seeds: the progress callback records each generation's wall time and best
parameters, and the best's noiseless final error is computed after the search, outside the
timing (time 0 is before the seed is built). Then the whole planner as the node runs it
(plan_recovery: the DE's share of deadline_s, then Levenberg-Marquardt in the rest) at
deadline_s 0.2, 0.4, 0.8, 1.6 s until its rank-1 candidate is predicted within 2 cm.

Prints, per vehicle: `recovery_ready_s_p50_<v>` (spawn to active), `fault_to_plan_s_p50_cold_<v>`
(to recovery/plan), `fault_to_setpoint_s_p50_cold_<v>` (to the first plan setpoint),
`first_plan_generations_p50_cold_<v>`, `first_fault_numba_overloads_<v>` (overloads compiled or
loaded after the fault, over all runs: 0 when the warm-up covers the first plan) and, with
empty-cache runs, `recovery_ready_s_empty_cache_<v>` and `fault_to_setpoint_s_empty_cache_<v>`;
then `plan_parameters_<v>` (8 per driven thruster), `plan_generation_s_p50_<v>`,
`plan_error_m_p50_at_de_budget_<v>` (the DE best's error at the DE's share of the node's
deadline, 0.4 s), `plan_time_to_eps_s_p50_<v>` (p50 over the seeds of the first time the DE's
best is predicted within tolerance_m = 2 cm; inf for a seed that never got there within the
generation cap, counted in `plan_time_to_eps_unreached_<v>`), `plan_deadline_to_eps_s_p50_<v>`
(the least deadline_s tried at which the whole planner's best is within 2 cm; inf: none).
Last `fault_to_setpoint_s_p50_cold` (target <= 1.5 s for each vehicle): the larger of the two
vehicles' p50s. The p50s are over the runs on the numba cache as found; the empty-cache runs
are printed apart.
"""

import argparse
import dataclasses
import importlib.abc
import json
import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time

REPO = Path(__file__).resolve().parent.parent
VEHICLES = ('girona500', 'bluerov2_heavy')
START_POSITION = (0.0, 0.0, 5.0)
GOAL_AHEAD_M = 3.0
ODOMETRY_RATE_HZ = 20.0
READY_TIMEOUT_S = 300.0     # an empty numba cache compiles for 30 s of CPU, more when loaded
EVENT_TIMEOUT_S = 120.0
STOP_TIMEOUT_S = 15.0
CURVE_TIMES_S = (0.05, 0.1, 0.2, 0.4, 0.8, 1.6, 3.2, 6.4)
DEADLINES_S = (0.2, 0.4, 0.8, 1.6)     # the whole planner's deadlines tried, s
CHILD_FLAG = '--child'


# The node's process ------------------------------------------------------------------------
class _ImportLog(importlib.abc.MetaPathFinder):
    """Log the name and time of every module import attempted; find nothing itself."""

    def __init__(self, write) -> None:
        self._write = write

    def find_spec(self, name: str, path, target=None) -> None:
        """Log the import; None: the other finders go on as usual."""
        self._write({'kind': 'import', 'name': name, 't': time.monotonic()})
        return None


def child(report: str, ros_args: list[str]) -> None:
    """Run the recovery node's console-script main(), every numba overload and import logged."""
    lock = threading.Lock()
    log = open(report, 'a', buffering=1)

    def write(entry: dict) -> None:
        with lock:
            log.write(json.dumps(entry) + '\n')

    sys.meta_path.insert(0, _ImportLog(write))
    from numba.core.dispatcher import Dispatcher

    original = Dispatcher.compile
    local = threading.local()

    def compile_logged(self, sig):
        # Every new signature goes through Dispatcher.compile: a cache load or a compilation.
        before = len(self.overloads)
        hits = sum(self._cache_hits.values())
        depth = getattr(local, 'depth', 0)
        local.depth = depth + 1
        started = time.monotonic()
        try:
            return original(self, sig)
        finally:
            local.depth = depth
            if len(self.overloads) > before:
                function = self.py_func
                write({'kind': 'numba', 'start': started, 'end': time.monotonic(),
                       'name': f'{function.__module__}.{function.__qualname__}',
                       'signature': str(sig)[:300], 'depth': depth,
                       'source': 'cache' if sum(self._cache_hits.values()) > hits
                       else 'compiled', 'thread': threading.current_thread().name})

    Dispatcher.compile = compile_logged
    sys.argv = ['recovery_node', *ros_args]
    from auv_fault_recovery import node_main

    node_main.recovery_node()


# The probe ----------------------------------------------------------------------------------
class RunProbe:
    """A probe node in one run's namespace: the node's outputs, timed; odometry, goal, faults."""

    def __init__(self, namespace: str, vehicle) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
        from nav_msgs.msg import Odometry
        from std_msgs.msg import Float64MultiArray, String
        from auv_fault_recovery import conversions
        from auv_fault_recovery.recovery_node import LATCHED

        self.vehicle = vehicle
        self.condition = threading.Condition()
        self.times: dict = {}
        self.statuses: list = []
        self.plan: dict | None = None
        self.driven: tuple = ()
        self.faulted = False
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('bench_cold_start_probe', namespace=namespace,
                                      context=self.context)
        commands = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(String, 'recovery/status', self._on_status, LATCHED)
        self.node.create_subscription(String, 'recovery/plan', self._on_plan, LATCHED)
        self.node.create_subscription(Float64MultiArray, 'thruster_setpoints',
                                      self._on_setpoint, commands)
        self._odometry = self.node.create_publisher(Odometry, 'odometry',
                                                    qos_profile_sensor_data)
        self._goal = self.node.create_publisher(conversions.PointStamped, 'goal', LATCHED)
        self._faults = self.node.create_publisher(Float64MultiArray, 'thruster_faults', LATCHED)
        from auv_fault_recovery.core.sim import initial_state

        self._state = initial_state(vehicle, position=START_POSITION)
        self._timer = None
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            while not self._stopping.is_set() and self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            pass

    def _mark(self, name: str) -> None:
        """Record the first time of an event (the condition held)."""
        if name not in self.times:
            self.times[name] = time.monotonic()
            self.condition.notify_all()

    def _on_status(self, msg) -> None:
        status = json.loads(msg.data)
        with self.condition:
            self.statuses.append(status)
            state = status.get('lifecycle_state')
            if state in ('configuring', 'active'):
                self._mark(state)
            if state == 'active' and status.get('state') == 'idle' and \
                    'ready (odometry and goal received)' in (status.get('reason') or ''):
                self._mark('idle_ready')
            if self.faulted and status.get('state') == 'planning':
                self._mark('planning')
            self.condition.notify_all()

    def _on_plan(self, msg) -> None:
        with self.condition:
            if self.faulted and self.plan is None:
                self.plan = json.loads(msg.data)
                self._mark('plan')

    def _on_setpoint(self, msg) -> None:
        with self.condition:
            if not self.faulted:
                return
            self._mark('hold')
            if any(msg.data[j] != 0.0 for j in self.driven):
                self._mark('plan_setpoint')

    def wait(self, name: str, timeout: float, process: subprocess.Popen) -> bool:
        """Wait for an event; False at the timeout or when the node's process has ended."""
        deadline = time.monotonic() + timeout
        with self.condition:
            while name not in self.times:
                left = deadline - time.monotonic()
                if left <= 0.0 or process.poll() is not None:
                    return False
                self.condition.wait(min(left, 0.5))   # woken by every message, or to poll
        return True

    def _publish_odometry(self) -> None:
        from auv_fault_recovery import conversions

        self._odometry.publish(conversions.state_to_odometry(
            self._state, self.node.get_clock().now().to_msg()))

    def start_vehicle(self) -> None:
        """Start the odometry at ODOMETRY_RATE_HZ and send the goal GOAL_AHEAD_M ahead."""
        from builtin_interfaces.msg import Time
        from auv_fault_recovery import conversions

        self._timer = self.node.create_timer(1.0 / ODOMETRY_RATE_HZ, self._publish_odometry)
        self._goal.publish(conversions.goal_to_msg(
            (START_POSITION[0] + GOAL_AHEAD_M, START_POSITION[1], START_POSITION[2]), Time()))

    def publish_fault(self, dead: int) -> float:
        """Publish one dead thruster as the fault monitor does; return the time it was sent."""
        from auv_fault_recovery import conversions
        from auv_fault_recovery.core.model import FaultState

        n = self.vehicle.thruster_count
        faults = FaultState.with_dead(n, [dead])
        msg = conversions.fault_state_to_msg(faults, self.vehicle.thruster_names)
        with self.condition:
            self.driven = tuple(j for j in self.vehicle.indices_in_group('horizontal')
                                if j != dead)
            self.faulted = True
            sent = time.monotonic()
        self._faults.publish(msg)
        return sent

    def close(self) -> None:
        """Stop spinning and release the node and its context."""
        import rclpy

        self._stopping.set()
        self._thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def stop_process(process: subprocess.Popen) -> int | None:
    """SIGINT the node's process; kill it after STOP_TIMEOUT_S; return its exit code."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        return process.wait(timeout=STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        return None


def read_report(path: Path) -> list[dict]:
    """Return the entries the node's process logged."""
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def cold_run(vehicle_name: str, index: int, empty_cache: bool, work: Path) -> dict:
    """Start a fresh recovery node, fault it once; return the run's figures."""
    from auv_fault_recovery.core.model import load_vehicle_config

    path = REPO / 'config' / f'{vehicle_name}.yaml'
    vehicle = load_vehicle_config(str(path))
    horizontal = vehicle.indices_in_group('horizontal')
    dead = horizontal[index % len(horizontal)]
    tag = f'{vehicle_name}_{index}' + ('_empty' if empty_cache else '')
    namespace = f'/bench_cold_{tag}'
    report = work / f'{tag}.jsonl'
    log_path = work / f'{tag}.log'
    env = dict(os.environ)
    if empty_cache:
        env['NUMBA_CACHE_DIR'] = str(work / f'numba_cache_{tag}')
    probe = RunProbe(namespace, vehicle)
    log = open(log_path, 'w')
    spawned = time.monotonic()
    process = subprocess.Popen(
        [sys.executable, str(Path(__file__).resolve()), CHILD_FLAG, str(report), '--ros-args',
         '-r', f'__ns:={namespace}', '-p', f'vehicle_config:={path}'],
        env=env, stdout=log, stderr=subprocess.STDOUT)
    result: dict = {'vehicle': vehicle_name, 'index': index, 'empty_cache': empty_cache,
                    'dead': vehicle.thruster_names[dead]}
    finished = False
    try:
        if not probe.wait('active', READY_TIMEOUT_S, process):
            raise RuntimeError(f'{tag}: not active within {READY_TIMEOUT_S:.0f} s')
        result['ready_s'] = probe.times['active'] - spawned
        result['said_configuring'] = 'configuring' in probe.times
        probe.start_vehicle()
        if not probe.wait('idle_ready', EVENT_TIMEOUT_S, process):
            raise RuntimeError(f'{tag}: the status never said ready for a fault')
        sent = probe.publish_fault(dead)
        for name in ('hold', 'plan', 'plan_setpoint'):
            if not probe.wait(name, EVENT_TIMEOUT_S, process):
                raise RuntimeError(f'{tag}: no {name} within {EVENT_TIMEOUT_S:.0f} s of the '
                                   'fault')
        for name in ('hold', 'plan', 'plan_setpoint'):
            result[f'{name}_s'] = probe.times[name] - sent
        result['plan'] = {key: probe.plan.get(key) for key in (
            'generations', 'stop_reason', 'strategy_label', 'predicted_final_error_m')}
        result['plan']['total_s'] = probe.plan.get('timings', {}).get('total_s')
        finished = True
    finally:
        probe.close()
        if not finished:        # a failure or an interruption: no node is left running
            stop_process(process)
            log.close()
            sys.stderr.write(log_path.read_text()[-4000:])
    result['exit_code'] = stop_process(process)
    log.close()
    text = log_path.read_text()
    match = re.search(r'rollout kernels ready in ([0-9.]+) s', text)
    result['warm_up_s'] = float(match.group(1)) if match else math.nan
    entries = read_report(report)
    result.update(classify(entries, sent))
    return result


def classify(entries: list[dict], fault: float) -> dict:
    """Split the node's numba overloads and imports into those of the start and of the fault."""
    numba = [e for e in entries if e['kind'] == 'numba']
    top = [e for e in numba if e['depth'] == 0]
    at_start = [e for e in top if e['start'] < fault]
    at_fault = [e for e in numba if e['start'] >= fault]
    imports = [e['name'] for e in entries if e['kind'] == 'import' and e['t'] >= fault]
    started = sum(e['kind'] == 'import' and e['t'] < fault for e in entries)
    return {
        'start_compiled': sum(e['source'] == 'compiled' for e in at_start),
        'start_loaded': sum(e['source'] == 'cache' for e in at_start),
        'start_numba_s': sum(e['end'] - e['start'] for e in at_start),
        'fault_overloads': [(e['name'], e['source'], e['end'] - e['start'], e['thread'],
                             e['signature']) for e in at_fault if e['depth'] == 0],
        'fault_overload_count': len(at_fault),
        'start_import_count': started,
        'fault_imports': sorted({name.split('.')[0] for name in imports}),
        'fault_import_count': len(imports),
    }


def describe(result: dict) -> str:
    """Return one run's line."""
    plan = result['plan']
    cache = 'empty numba cache' if result['empty_cache'] else 'numba cache as found'
    overloads = result['fault_overloads']
    at_fault = 'nothing compiled or loaded' if not overloads else '; '.join(
        f'{name} {source} in {seconds:.2f} s ({thread})'
        for name, source, seconds, thread, _ in overloads)
    imports = ', '.join(result['fault_imports']) or 'none'
    r = result
    return (f'{r["vehicle"]} run {r["index"]} ({cache}; {r["dead"]} dead): ready '
            f'{r["ready_s"]:.2f} s after the spawn (warm-up {r["warm_up_s"]:.1f} s: '
            f'{r["start_compiled"]} kernels compiled, {r["start_loaded"]} loaded, '
            f'{r["start_numba_s"]:.2f} s; {r["start_import_count"]} modules imported; '
            f'configuring seen in the status: {r["said_configuring"]}); fault -> hold '
            f'{r["hold_s"]:.3f} s, plan {r["plan_s"]:.3f} s ({plan["generations"]} '
            f'generations, {plan["stop_reason"]}, computed in {plan["total_s"]:.2f} s, flies '
            f'{plan["strategy_label"]}, predicted {plan["predicted_final_error_m"]:.3f} m), '
            f'plan setpoint {r["plan_setpoint_s"]:.3f} s; after the fault: {at_fault}; '
            f'{r["fault_import_count"]} modules imported (packages: {imports}); exit '
            f'{r["exit_code"]}')


def cold_start(options: argparse.Namespace) -> dict:
    """Run the cold-start part; print its lines; return the p50s per vehicle."""
    import numpy as np

    summary = {}
    with tempfile.TemporaryDirectory(prefix='bench_cold_start_') as folder:
        work = Path(folder)
        for vehicle in options.vehicles:
            runs = []
            for index in range(options.runs + options.empty_cache_runs):
                empty = index < options.empty_cache_runs
                result = cold_run(vehicle, index, empty, work)
                print(describe(result), flush=True)
                runs.append(result)
            shared = [r for r in runs if not r['empty_cache']]
            empty = [r for r in runs if r['empty_cache']]
            overloads = sum(r['fault_overload_count'] for r in runs)
            summary[vehicle] = float(np.median([r['plan_setpoint_s'] for r in shared]))
            print(f'BENCH recovery_ready_s_p50_{vehicle} '
                  f'{np.median([r["ready_s"] for r in shared]):.2f}')
            print(f'BENCH fault_to_plan_s_p50_cold_{vehicle} '
                  f'{np.median([r["plan_s"] for r in shared]):.3f}')
            print(f'BENCH fault_to_setpoint_s_p50_cold_{vehicle} {summary[vehicle]:.3f}')
            print(f'BENCH first_plan_generations_p50_cold_{vehicle} '
                  f'{np.median([r["plan"]["generations"] for r in shared]):.0f}')
            print(f'BENCH first_fault_numba_overloads_{vehicle} {overloads}')
            if empty:
                print(f'BENCH recovery_ready_s_empty_cache_{vehicle} '
                      f'{np.median([r["ready_s"] for r in empty]):.2f}')
                print(f'BENCH fault_to_setpoint_s_empty_cache_{vehicle} '
                      f'{np.median([r["plan_setpoint_s"] for r in empty]):.3f}')
    return summary


# The anytime curve --------------------------------------------------------------------------
def anytime(vehicle_name: str, options: argparse.Namespace) -> None:
    """Run the planner's search on one vehicle, several seeds; print its curve and figures."""
    from auv_fault_recovery.core.control import ReallocationFeedback
    from auv_fault_recovery.core.model import FaultState, load_vehicle_config
    from auv_fault_recovery.core.planning import differential_evolution, reallocation_seed
    from auv_fault_recovery.core.recovery import ExecutiveSettings
    from auv_fault_recovery.core.sim import batched_rollout, initial_state, rollout_costs, \
        RolloutSetup
    import numpy as np

    vehicle = load_vehicle_config(str(REPO / 'config' / f'{vehicle_name}.yaml'))
    n = vehicle.thruster_count
    dead = vehicle.indices_in_group('horizontal')[0]
    settings = ExecutiveSettings.from_values({})
    planner = settings.planner
    setup = RolloutSetup(vehicle, FaultState.with_dead(n, [dead]),
                         tuple(initial_state(vehicle, position=START_POSITION)),
                         (START_POSITION[0] + GOAL_AHEAD_M, START_POSITION[1]),
                         **dict(settings.setup_args))
    target = np.array(setup.target)
    de_budget = planner.search.deadline_s * ((1.0 - planner.refine_share) if planner.refine
                                             else 1.0)

    def make_seed() -> np.ndarray:
        law = ReallocationFeedback(setup.vehicle, setup.faults,
                                   (*setup.target, setup.start[2]), setup.start[2])
        return reallocation_seed(setup, law)[None]

    # Warm kernels: the open-loop kernel (costs) and the feedback kernel (the seed).
    rollout_costs(setup, np.zeros((2, setup.parameter_count)), planner.threads)
    make_seed()
    times_to_eps, per_generation, at_budget, curves = [], [], [], []
    for seed in range(options.seeds):
        search = dataclasses.replace(planner.search, deadline_s=math.inf, seed=seed,
                                     max_generations=options.generations,
                                     islands=max(planner.search.islands, planner.top_n))
        records: list = []
        started = time.perf_counter()
        initial = make_seed()
        seeded_s = time.perf_counter() - started
        result = differential_evolution(
            lambda thetas: rollout_costs(setup, thetas, planner.threads),
            setup.parameter_bounds(), search, initial=initial,
            progress=lambda report: records.append((report.elapsed_s, report.best_x)))
        # Outside the timing: the noiseless final error of each generation's best.
        times = seeded_s + np.array([t for t, _ in records])
        finals = batched_rollout(setup, np.array([x for _, x in records])).final_state
        errors = np.linalg.norm(finals[:, :2] - target, axis=1)
        within = np.flatnonzero(errors <= setup.tolerance)
        time_to_eps = float(times[within[0]]) if len(within) else math.inf
        times_to_eps.append(time_to_eps)
        per_generation.append((times[-1] - times[0]) / max(len(times) - 1, 1))
        curve = [float(errors[times <= mark][-1]) if np.any(times <= mark) else math.nan
                 for mark in CURVE_TIMES_S]
        curves.append(curve)
        done = times <= de_budget
        at_budget.append(float(errors[done][-1]) if np.any(done) else math.nan)
        print(f'{vehicle_name} seed {seed}: {result.generations} generations '
              f'({result.stop_reason}) in {times[-1]:.2f} s (seed {seeded_s * 1e3:.0f} ms), '
              f'best within {setup.tolerance * 100:.0f} cm at '
              + (f'{time_to_eps:.3f} s (generation {within[0] + 1})' if len(within) else
                 'no generation') + f'; final error {errors[-1]:.4f} m', flush=True)
    # p50 over the seeds that had finished a generation by then (none: n/a).
    columns = [[c[i] for c in curves if math.isfinite(c[i])] for i in range(len(CURVE_TIMES_S))]
    print(f'{vehicle_name} anytime curve, DE best predicted final error p50 over '
          f'{options.seeds} seeds: ' + ', '.join(
              f'{mark:g} s ' + (f'{np.median(column):.3f} m' if column else 'n/a')
              for mark, column in zip(CURVE_TIMES_S, columns)))
    unreached = sum(not math.isfinite(t) for t in times_to_eps)
    needed = deadline_to_eps(setup, options.seeds)
    print(f'BENCH plan_parameters_{vehicle_name} {setup.parameter_count}')
    print(f'BENCH plan_generation_s_p50_{vehicle_name} {np.median(per_generation):.4f}')
    print(f'BENCH plan_error_m_p50_at_de_budget_{vehicle_name} {np.nanmedian(at_budget):.4f}')
    print(f'BENCH plan_time_to_eps_s_p50_{vehicle_name} {np.median(times_to_eps):.3f}')
    print(f'BENCH plan_time_to_eps_unreached_{vehicle_name} {unreached}')
    print(f'BENCH plan_deadline_to_eps_s_p50_{vehicle_name} {np.median(needed):.2f}')


def deadline_to_eps(setup, seeds: int) -> list:
    """
    Return per seed the least deadline_s of DEADLINES_S at which the planner's best is within ε.

    The planner as the node runs it (plan_recovery on the node's defaults: the DE's share of the
    deadline, then Levenberg-Marquardt in the rest), at increasing deadlines; its best is the
    rank-1 candidate after the refinement, by its noiseless final error. inf where none did.
    """
    from auv_fault_recovery.core.planning import plan_recovery
    from auv_fault_recovery.core.recovery import ExecutiveSettings
    import numpy as np

    target = np.array(setup.target)
    needed = []
    for seed in range(seeds):
        found = math.inf
        errors = []
        for deadline in DEADLINES_S:
            # Two noisy runs (the least allowed): only the candidates are read here.
            settings = ExecutiveSettings.from_values(
                {'seed': seed, 'deadline_s': deadline, 'noise_runs': 2})
            plan = plan_recovery(setup, settings.planner)
            error = float(np.linalg.norm(plan.candidate_paths[0, -1] - target))
            errors.append(f'{deadline:g} s {error:.4f} m ({plan.generations} generations)')
            if error <= setup.tolerance:
                found = deadline
                break
        needed.append(found)
        print(f'{setup.vehicle.name} seed {seed}, whole planner (DE, then LM) at deadline_s: '
              + ', '.join(errors), flush=True)
    return needed


def main() -> None:
    """Run both parts and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--runs', type=int, default=3,
                        help='fresh node starts per vehicle on the numba cache as found')
    # Default 0: each such start compiles for about 35 s (60 to 70 s on a loaded machine).
    parser.add_argument('--empty-cache-runs', type=int, default=0,
                        help='more starts per vehicle with an empty NUMBA_CACHE_DIR')
    parser.add_argument('--seeds', type=int, default=5, help='anytime-curve seeds per vehicle')
    parser.add_argument('--generations', type=int, default=600,
                        help='generation cap of the anytime curve (the node budget)')
    parser.add_argument('--vehicles', nargs='+', default=list(VEHICLES), choices=VEHICLES)
    parser.add_argument('--skip-nodes', action='store_true', help='only the anytime curve')
    parser.add_argument('--skip-anytime', action='store_true', help='only the cold starts')
    options = parser.parse_args()
    if options.runs < 1 and not options.skip_nodes:
        parser.error('--runs must be >= 1')
    print(f'load average at the start: {" ".join(f"{x:.2f}" for x in os.getloadavg())} '
          f'({os.cpu_count()} cores)', flush=True)
    summary = {}
    if not options.skip_nodes:
        from auv_fault_recovery.ros_env import isolated_ros_env

        with isolated_ros_env(keep_existing=True):
            summary = cold_start(options)
    if not options.skip_anytime:
        for vehicle in options.vehicles:
            anytime(vehicle, options)
    print(f'load average at the end: {" ".join(f"{x:.2f}" for x in os.getloadavg())}')
    if summary:
        print(f'BENCH fault_to_setpoint_s_p50_cold {max(summary.values()):.3f}')


if __name__ == '__main__':
    if len(sys.argv) > 2 and sys.argv[1] == CHILD_FLAG:
        child(sys.argv[2], sys.argv[3:])
    else:
        main()
