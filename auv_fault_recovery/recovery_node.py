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
Recovery node: on a thruster fault, plans a policy for the thrusters left and flies it.

On a new fault set it snapshots the odometry, the goal, the faults and its parameters, and runs
the core's recovery computation (island DE, n distinct candidates, covariance selection;
core/planner.py) in a worker thread, so the executor keeps serving parameters, odometry and
diagnostics. Until the plan starts it commands a safe hold: zero on the horizontal thrusters,
the depth hold on the vertical ones. The plan starts at t0 = t_fault + lead, from the state the
planning model predicts for t0 under that hold; lead = deadline_s + start_margin_s of wall
time, scaled to the node clock's measured rate (sim time may run faster than the wall). From
t0 it publishes u(t - t0) on the driven thrusters at control_rate_hz, the depth hold on the
vertical ones, 0 on the rest; after the horizon T it holds (zeros) and reports done.

A fault that arrives before any odometry or goal waits for them (status waiting). A new or
changed fault during planning cancels the search and restarts with the new fault set; a fault
set that leaves the vehicle unsteerable or an exception in the worker ends in status failed
with the reason, and zero setpoints; the node keeps running. A fault set that clears (all
healthy) cancels everything and stops publishing setpoints (status idle).
"""

import math
import threading
import time
from typing import Any

from auv_fault_recovery import conversions
from auv_fault_recovery.core import dynamics
from auv_fault_recovery.core.faults import FaultState
from auv_fault_recovery.core.planner import plan_recovery, PlannerSettings, RecoveryInfeasible, \
    RecoveryPlan
from auv_fault_recovery.core.receding_horizon import continued_setup, PlanLibrary, \
    predict_under_plan, remaining_horizon, shifted_warm_start
from auv_fault_recovery.core.robustness import COVARIANCE_METRICS
from auv_fault_recovery.core.rollout import batched_rollout, hold_commands, RolloutSetup, \
    simulate_step
from auv_fault_recovery.core.search import SearchProgress, SearchSettings
from auv_fault_recovery.core.vehicle import default_vehicle_config_path, load_vehicle_config
from auv_fault_recovery.node_main import spin_node
from geometry_msgs.msg import PointStamped, PoseStamped
from nav_msgs.msg import Odometry, Path
import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, \
    SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
COMMANDS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

# name: (default, description, (low, high) or None, read_only)
PARAMETERS: dict[str, tuple] = {
    'vehicle_config': ('', 'Vehicle model YAML; empty = the bundled Girona 500 '
                       '(config/girona500.yaml).', None, True),
    'alpha': (0.5, 'Eq. (6) weight of the reward R against the covariance C.', (0.0, 1.0),
              False),
    'n_top': (5, 'Distinct candidate policies analysed (paper: 5).', (1, 20), False),
    'noise_runs': (30, 'Noisy re-simulations per candidate (paper: 30).', (2, 1000), False),
    'noise_std': (0.05, 'Gaussian command noise sigma of the robustness runs, command units.',
                  (0.0, 1.0), False),
    'tolerance_m': (0.02, 'Epsilon around the target for the time to target (paper: 2 cm).',
                    (0.001, 5.0), False),
    'near_m': (0.2, 'Second success radius of the candidate table; only candidates whose '
               'noiseless run ends this close may be selected (while any does).',
               (0.001, 10.0), False),
    'horizon_s': (60.0, 'Plan horizon T (predecessors: 60 s).', (1.0, 600.0), False),
    'dt_s': (0.1, 'Planning model step; the horizon must be a whole number of steps.',
             (0.005, 1.0), False),
    'velocity_weight': (50.0, 'w of eq. (2): weight of the final speed error, s.',
                        (0.0, 10000.0), False),
    'fourier_order': (3, 'Order n of the Fourier basis: 2 (n + 1) parameters per thruster.',
                      (0, 10), False),
    'population_factor': (1.0, 'DE population per island, times the parameter count.',
                          (0.25, 50.0), False),
    'mutation_min': (0.8, 'Lower end of the dithered DE mutation F.', (0.01, 2.0), False),
    'mutation_max': (0.9, 'Upper end of the dithered DE mutation F.', (0.01, 2.0), False),
    'crossover': (0.95, 'DE crossover probability CR.', (0.0, 1.0), False),
    'max_generations': (600, 'DE generation budget.', (1, 1000000), False),
    'deadline_s': (0.8, 'Wall-clock budget of the search; the best so far is used.',
                   (0.05, 600.0), False),
    'start_margin_s': (0.2, 'Wall time added to deadline_s before the plan starts (the '
                       'robustness runs and publishing).', (0.0, 60.0), False),
    'min_separation_m': (0.1, 'Candidates must differ by this much somewhere on their path.',
                         (0.0, 100.0), False),
    'covariance_metric': ('product', 'Eq. (4) metric: product, trace, determinant or '
                          'max_eigenvalue.', None, False),
    'seed': (0, 'Seed of the search and of the robustness noise.', (0, 2 ** 31 - 1), False),
    'threads': (1, 'Threads of the rollouts. 1 leaves a core to the executor and DDS: with 2 '
                'on a 2-core computer the 99th percentile of the odometry callback gaps went '
                'over 50 ms while planning (test_recovery_node.py).', (1, 64), False),
    'replan_period_s': (0.0, 'Replan from the odometry this often while executing; 0 = off '
                        '(the paper: one open-loop plan).', (0.0, 3600.0), False),
    'replan_deviation_m': (0.1, 'Replan when the vehicle is this far from the predicted path; '
                           '0 = off (the paper). Half the 0.2 m success radius: with it (and '
                           'replan_end_error_m) the default demo reached the goal on 8 seeds '
                           'of 8; runs that flew one open-loop plan, 1 of 3.', (0.0, 1000.0),
                           False),
    'replan_end_error_m': (0.1, 'Replan when the running plan is predicted to end this far '
                           'from the goal, while more than min_replan_horizon_s is left (the '
                           'running plan seeds the search, so the replan refines it); 0 = off '
                           '(the paper).', (0.0, 1000.0), False),
    'min_replan_horizon_s': (10.0, 'A replan plans over the remaining horizon, at least this.',
                             (0.5, 600.0), False),
    'warm_start': (True, 'Seed the search with the running plan (shifted) and with earlier '
                   'plans for the same fault and a similar relative goal.', None, False),
    'plan_library_size': (50, 'Plans kept for warm starts; 0 = none.', (0, 10000), True),
    'control_rate_hz': (20.0, 'Rate of thruster_setpoints while holding or executing; twice '
                        'the plan step rate at dt = 0.1 s, so a step starts within 50 ms.',
                        (1.0, 1000.0), True),
    'status_rate_hz': (5.0, 'Highest rate of recovery/status progress messages.', (0.1, 100.0),
                       False),
}


def _descriptor(name: str, default: Any, description: str, bounds, read_only: bool):
    descriptor = ParameterDescriptor(name=name, description=description, read_only=read_only)
    if bounds is not None and isinstance(default, float):
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=float(bounds[0]), to_value=float(bounds[1]), step=0.0)]
    elif bounds is not None and isinstance(default, int):
        descriptor.integer_range = [IntegerRange(from_value=int(bounds[0]),
                                                 to_value=int(bounds[1]), step=1)]
    return descriptor


def check_parameters(values: dict) -> str | None:
    """Return why a full set of parameter values is inconsistent, or None when it is fine."""
    for name, (default, _, bounds, _) in PARAMETERS.items():
        value = values[name]
        if bounds is not None and not (bounds[0] <= value <= bounds[1]):
            return f'{name} must be in [{bounds[0]}, {bounds[1]}], got {value}'
        if isinstance(value, float) and not math.isfinite(value):
            return f'{name} must be finite, got {value}'
    if values['mutation_min'] > values['mutation_max']:
        return (f'mutation_min ({values["mutation_min"]}) must not exceed mutation_max '
                f'({values["mutation_max"]})')
    steps = values['horizon_s'] / values['dt_s']
    if abs(steps - round(steps)) > 1e-6 * steps:
        return (f'horizon_s ({values["horizon_s"]}) must be a whole number of dt_s '
                f'({values["dt_s"]}) steps')
    if values['covariance_metric'] not in COVARIANCE_METRICS:
        return f'covariance_metric must be one of {COVARIANCE_METRICS}'
    return None


class RecoveryNode(Node):
    """Searches for a recovery policy after a fault and commands the remaining thrusters."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recovery_node', **kwargs)
        self._lock = threading.Lock()
        # Callbacks first, so that the declarations below go through validation too.
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._values: dict = {}
        for name, (default, description, bounds, read_only) in PARAMETERS.items():
            self.declare_parameter(name, default,
                                   _descriptor(name, default, description, bounds, read_only))
            self._values[name] = self.get_parameter(name).value
        path = self._values['vehicle_config'] or str(default_vehicle_config_path())
        self._vehicle = load_vehicle_config(path)
        self._n = self._vehicle.thruster_count

        self._odometry: tuple | None = None        # (stamp_s, state vector)
        self._goal: np.ndarray | None = None
        self._faults = FaultState.healthy(self._n)
        self._mode = 'idle'               # idle waiting planning executing done failed
        self._reason = ''
        self._job = 0
        self._cancel: threading.Event | None = None
        self._plan: RecoveryPlan | None = None
        self._plan_start_s = math.nan
        self._hold_depth = math.nan
        self._progress: dict = {}
        self._pending: tuple | None = None          # (plan, start_s) of a finished replan
        self._replan_active = False
        self._replans = 0
        self._last_replan_s = math.nan
        self._last_replan_reason = ''
        self._replan_retry_s = -math.inf            # node clock: no replan before this
        self._end_error_replanned = None            # (plan, its predicted final error)
        self._mission_end_s = math.nan
        self._library = PlanLibrary(capacity=self._values['plan_library_size'])  # 0 = none
        self._last_status_wall = 0.0
        self._clock_samples: list = []              # (wall, node clock) pairs

        self._setpoints_pub = self.create_publisher(Float64MultiArray, 'thruster_setpoints',
                                                    COMMANDS)
        self._status_pub = self.create_publisher(String, 'recovery/status', LATCHED)
        self._plan_pub = self.create_publisher(String, 'recovery/plan', LATCHED)
        self._path_pub = self.create_publisher(Path, 'recovery/path', LATCHED)
        self.create_subscription(Odometry, 'odometry', self._on_odometry,
                                 qos_profile_sensor_data)
        self.create_subscription(Float64MultiArray, 'thruster_faults', self._on_faults, LATCHED)
        self.create_subscription(PointStamped, 'goal', self._on_goal, LATCHED)
        self.create_timer(1.0 / self._values['control_rate_hz'], self._control_step)
        self._publish_status(force=True)
        self.get_logger().info(f'recovery_node ready: {self._vehicle.name}, thrusters '
                               f'{", ".join(self._vehicle.thruster_names)}')

    # Parameters -------------------------------------------------------------------------
    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        if not hasattr(self, '_values') or len(self._values) < len(PARAMETERS):
            return SetParametersResult(successful=True)   # declaration: defaults are valid
        values = dict(self._values)
        for parameter in parameters:
            if parameter.name not in PARAMETERS:
                continue
            default = PARAMETERS[parameter.name][0]
            value = parameter.value
            if isinstance(default, float) and isinstance(value, int) and \
                    not isinstance(value, bool):
                value = float(value)
            if type(value) is not type(default):
                return SetParametersResult(successful=False, reason=(
                    f'{parameter.name} must be a {type(default).__name__}, got {value!r}'))
            values[parameter.name] = value
        reason = check_parameters(values)
        return SetParametersResult(successful=reason is None, reason=reason or '')

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        # Taken by the next planning run: a running search keeps the snapshot it started with.
        for parameter in parameters:
            if parameter.name in PARAMETERS:
                value = parameter.value
                if isinstance(PARAMETERS[parameter.name][0], float):
                    value = float(value)
                self._values[parameter.name] = value

    def planner_settings(self) -> tuple:
        """Return (PlannerSettings, setup keyword arguments) from the current parameters."""
        v = dict(self._values)
        search = SearchSettings(
            population_factor=v['population_factor'], islands=v['n_top'],
            mutation=(v['mutation_min'], v['mutation_max']), crossover=v['crossover'],
            max_generations=v['max_generations'], deadline_s=v['deadline_s'], seed=v['seed'])
        settings = PlannerSettings(
            search=search, top_n=v['n_top'], min_separation_m=v['min_separation_m'],
            noise_runs=v['noise_runs'], noise_std=v['noise_std'], noise_seed=v['seed'],
            alpha=v['alpha'], covariance_metric=v['covariance_metric'], near_m=v['near_m'],
            threads=v['threads'])
        setup_args = {'horizon': v['horizon_s'], 'dt': v['dt_s'],
                      'velocity_weight': v['velocity_weight'], 'tolerance': v['tolerance_m'],
                      'basis_order': v['fourier_order']}
        return settings, setup_args

    # Inputs -----------------------------------------------------------------------------
    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_odometry(self, msg: Odometry) -> None:
        try:
            position, quaternion, velocity = conversions.odometry_to_pose_velocity(msg)
        except ValueError as error:
            self.get_logger().error(f'ignoring odometry: {error}', throttle_duration_sec=2.0)
            return
        state = np.concatenate([position, quaternion, velocity, np.zeros(self._n)])
        now = self._now_s()
        with self._lock:
            first = self._odometry is None
            self._odometry = (now, state)
            self._clock_samples.append((time.monotonic(), now))
            cutoff = time.monotonic() - 3.0
            while len(self._clock_samples) > 2 and self._clock_samples[0][0] < cutoff:
                self._clock_samples.pop(0)
            waiting = self._mode == 'waiting'
        if first and waiting:
            self._start_planning()

    def _on_goal(self, msg: PointStamped) -> None:
        try:
            goal = conversions.goal_from_msg(msg)
        except ValueError as error:
            self.get_logger().error(f'ignoring goal: {error}', throttle_duration_sec=2.0)
            return
        with self._lock:
            self._goal = goal
            waiting = self._mode == 'waiting'
        self.get_logger().info(f'goal ({goal[0]:.2f}, {goal[1]:.2f}, {goal[2]:.2f}) m NED')
        if waiting:
            self._start_planning()

    def _on_faults(self, msg: Float64MultiArray) -> None:
        try:
            faults = conversions.fault_state_from_msg(msg, self._n)
        except ValueError as error:
            self.get_logger().error(f'ignoring thruster_faults: {error}',
                                    throttle_duration_sec=2.0)
            return
        with self._lock:
            if faults == self._faults:
                return
            self._faults = faults
        kinds = {self._vehicle.thruster_names[i]: faults.kind(i) for i in range(self._n)
                 if faults.kind(i) != 'healthy'}
        self.get_logger().warn(f'fault set changed: {kinds or "all healthy"}')
        if faults.is_healthy:
            self._cancel_job()
            self._set_mode('idle', 'all thrusters healthy')
            return
        self._start_planning()

    # Planning ---------------------------------------------------------------------------
    def clock_rate(self) -> float:
        """Return node-clock seconds per wall second over the last seconds (1 if unknown)."""
        with self._lock:
            samples = list(self._clock_samples)
        if len(samples) < 2 or samples[-1][0] - samples[0][0] < 0.2:
            return 1.0
        rate = (samples[-1][1] - samples[0][1]) / (samples[-1][0] - samples[0][0])
        return rate if rate > 0.0 else 1.0

    def _cancel_job(self) -> None:
        with self._lock:
            self._job += 1
            if self._cancel is not None:
                self._cancel.set()
            self._cancel = None
            self._plan = None
            self._pending = None
            self._replan_active = False

    def _lead_s(self) -> float:
        """Return node-clock seconds from now until a plan being started now takes over."""
        return (self._values['deadline_s'] + self._values['start_margin_s']) * \
            self.clock_rate()

    def _start_planning(self) -> None:
        """Plan from scratch for a new fault set; hold meanwhile."""
        self._cancel_job()
        with self._lock:
            odometry, goal, faults, job = self._odometry, self._goal, self._faults, self._job
            cancel = threading.Event()
            self._cancel = cancel
        if odometry is None or goal is None:
            missing = 'odometry' if odometry is None else 'goal'
            self._set_mode('waiting', f'fault set {faults.signature()}: waiting for {missing}')
            return
        settings, setup_args = self.planner_settings()
        stamp, state = odometry
        start_s = self._now_s() + self._lead_s()
        with self._lock:
            self._hold_depth = float(state[2])
            self._plan_start_s = start_s
            self._replans = 0
            self._mission_end_s = math.nan
        warm = bool(self._values['warm_start'])

        def prepare() -> tuple:
            start = self.predict_start(state, faults, start_s - stamp, setup_args['dt'])
            # The plan holds the depth measured at the fault, as the node's depth hold does.
            start[2] = state[2]
            setup = RolloutSetup(self._vehicle, faults, tuple(start), tuple(goal[:2]),
                                 **setup_args)
            initial = self._library.lookup(setup) if warm else None
            return setup, initial if initial is not None and len(initial) else None

        self._set_mode('planning', f'fault set {faults.signature()}')
        self._spawn(job, cancel, 'plan', start_s, prepare, settings)

    def _start_replan(self, reason: str) -> None:
        """Plan again from the odometry while the running plan keeps flying (bumpless)."""
        with self._lock:
            if self._replan_active or self._plan is None or self._odometry is None:
                return
            plan, plan_start, (stamp, state) = self._plan, self._plan_start_s, self._odometry
            job, cancel, goal, mission_end = self._job, self._cancel, self._goal, \
                self._mission_end_s
            self._replan_active = True
            self._last_replan_reason = reason
        settings, setup_args = self.planner_settings()
        now = self._now_s()
        # On the running plan's step grid, where the node switches commands (floor(t / dt)).
        dt = plan.setup.dt
        switch_s = plan_start + math.ceil((now + self._lead_s() - plan_start) / dt - 1e-9) * dt
        with self._lock:
            self._last_replan_s = now
        warm = bool(self._values['warm_start'])

        def prepare() -> tuple:
            old = plan.setup
            measured = np.array(state)
            measured[dynamics.STATE_ROTOR_OFFSET:] = 0.0
            start = predict_under_plan(old, plan.theta, measured, stamp - plan_start,
                                       switch_s - stamp)
            start[2] = old.start[2]
            horizon = remaining_horizon(mission_end - plan_start, switch_s - plan_start,
                                        setup_args['dt'], self._values['min_replan_horizon_s'])
            # The new plan continues the running plan's policy time on its basis, so the
            # running plan, shifted, is exactly one of the starting candidates. (The library
            # holds first plans only: nothing in it is on a continued basis.)
            shift = switch_s - plan_start
            setup = continued_setup(old, shift, start=tuple(start), target=tuple(goal[:2]),
                                    **{**setup_args, 'horizon': horizon})
            initial = shifted_warm_start(old, plan.theta, shift, setup)[None] if warm else None
            return setup, initial

        self.get_logger().info(f'replanning ({reason}): the new plan takes over at t = '
                               f'{switch_s:.2f} s')
        self._publish_status(force=True)
        self._spawn(job, cancel, 'replan', switch_s, prepare, settings)

    def _spawn(self, job: int, cancel: threading.Event, kind: str, start_s: float,
               prepare, settings: PlannerSettings) -> None:
        worker = threading.Thread(target=self._plan_worker, name=f'recovery_{kind}_{job}',
                                  daemon=True,
                                  args=(job, cancel, kind, start_s, prepare, settings))
        worker.start()

    def predict_start(self, state: np.ndarray, faults: FaultState, duration_s: float,
                      dt: float) -> np.ndarray:
        """Return the state after `duration_s` of the safe hold, by the planning model."""
        z_ref = float(state[2])
        for _ in range(max(0, int(round(duration_s / dt)))):
            state = simulate_step(self._vehicle, faults, state,
                                  hold_commands(self._vehicle, faults, state, z_ref), dt)
        return state

    def _plan_worker(self, job: int, cancel: threading.Event, kind: str, start_s: float,
                     prepare, settings: PlannerSettings) -> None:
        try:
            setup, initial = prepare()
            plan = plan_recovery(setup, settings, cancel=cancel, initial=initial,
                                 progress=lambda report: self._on_progress(job, report))
        except RecoveryInfeasible as error:
            self._finish_job(job, kind, None, start_s, f'infeasible: {error}')
            return
        except Exception as error:  # noqa: B902 - the node must outlive any worker failure
            self.get_logger().error(f'{kind} failed: {type(error).__name__}: {error}')
            self._finish_job(job, kind, None, start_s,
                             f'planning error: {type(error).__name__}: {error}')
            return
        if cancel.is_set():
            return   # superseded by a newer fault set; that job reports
        self._finish_job(job, kind, plan, start_s, '')

    def _on_progress(self, job: int, report: SearchProgress) -> None:
        with self._lock:
            if job != self._job:
                return
            self._progress = {'generation': report.generation, 'best_cost': report.best_cost,
                              'evaluations': report.evaluations,
                              'elapsed_s': report.elapsed_s}
        self._publish_status()

    def _finish_job(self, job: int, kind: str, plan: RecoveryPlan | None, start_s: float,
                    failure: str) -> None:
        with self._lock:
            if job != self._job:
                return
            if kind == 'replan':
                self._replan_active = False
                if plan is not None:
                    self._pending = (plan, start_s)
                else:
                    # Said before another replan can start; and no retry for one lead time.
                    self._last_replan_reason = f'replan failed: {failure}'
                    self._replan_retry_s = start_s
            else:
                self._plan = plan
                self._end_error_replanned = None
                if plan is not None:
                    self._mission_end_s = start_s + plan.setup.horizon
        if plan is None:
            if kind == 'replan':
                self.get_logger().warn(f'replan failed, the running plan goes on: {failure}')
                self._publish_status(force=True)
            else:
                self._set_mode('failed', failure)
            return
        if kind == 'plan':      # a replan's theta is on a continued basis no lookup matches
            self._library.add(plan.setup, plan.theta)
        late = self._now_s() - start_s
        self.get_logger().info(
            f'{kind} ready: selected rank {plan.selected_rank} of '
            f'{len(plan.table.candidates)}, {plan.generations} generations '
            f'({plan.stop_reason}), {plan.timings["total_s"]:.2f} s, predicted final error '
            f'{plan.predicted_final_error:.3f} m' +
            (f'; {late:.2f} s late on the predicted start' if late > 0 else ''))
        if kind == 'plan':
            self._publish_plan(plan, start_s)
            self._set_mode('executing', f'plan starts at t = {start_s:.2f} s')

    # Outputs ----------------------------------------------------------------------------
    def _control_step(self) -> None:
        now = self._now_s()
        swapped = None
        with self._lock:
            if self._pending is not None and now >= self._pending[1]:
                self._plan, self._plan_start_s = self._pending
                swapped, self._pending = self._pending, None
                self._replans += 1
            mode, plan, start_s = self._mode, self._plan, self._plan_start_s
            odometry, faults, depth = self._odometry, self._faults, self._hold_depth
            busy = self._replan_active or self._pending is not None
        if swapped is not None:
            self._publish_plan(*swapped)
        if mode == 'idle':
            return
        command = np.zeros(self._n)
        if mode in ('planning', 'executing') and odometry is not None:
            command = hold_commands(self._vehicle, faults, odometry[1], depth)
        if mode == 'executing' and plan is not None:
            t = now - start_s
            if t >= plan.setup.horizon and not busy:
                self._set_mode('done', f'plan finished; distance to goal '
                                       f'{self._distance_to_goal():.3f} m')
                command[:] = 0.0
            elif 0.0 <= t < plan.setup.horizon:
                # The command of the plan's step k, held over [t_k, t_k + dt) as the planning
                # model holds it: sampling the continuous policy at the timer's phase instead
                # would shift every step by up to one control period.
                k = min(plan.setup.steps - 1, int(math.floor(t / plan.setup.dt + 1e-9)))
                command[list(plan.setup.driven)] = plan.driven_commands(k * plan.setup.dt)
                if not busy:
                    self._check_replan(now, t, plan, odometry)
        self._setpoints_pub.publish(conversions.array_msg(command, self._vehicle.thruster_names))
        self._publish_status()

    def _check_replan(self, now: float, t: float, plan: RecoveryPlan, odometry) -> None:
        """Start a replan: period, the vehicle off the predicted path, the plan off the goal."""
        with self._lock:
            mission_end, last = self._mission_end_s, self._last_replan_s
            first_start = mission_end - (plan.setup.horizon if self._replans == 0 else math.nan)
            retry, refined = self._replan_retry_s, self._end_error_replanned
        if not now < mission_end or now < retry:
            return
        period = self._values['replan_period_s']
        since = now - (last if math.isfinite(last) else first_start)
        if period > 0.0 and since >= period:
            self._start_replan('period')
            return
        threshold = self._values['replan_deviation_m']
        if threshold > 0.0 and odometry is not None:
            k = min(len(plan.predicted_states) - 1, max(0, int(round(t / plan.setup.dt))))
            deviation = float(np.linalg.norm(odometry[1][:2] - plan.predicted_states[k, :2]))
            if deviation > threshold:
                self._start_replan(f'deviation {deviation:.2f} m')
                return
        # A plan that is predicted to miss the goal (the search ran out of time) is refined
        # while it flies; never in its last min_replan_horizon_s, so it does not extend the
        # mission. Once per plan, and only while each refinement gains at least 10 %: a goal
        # the search cannot get closer to does not keep a core busy for the whole mission.
        end_threshold = self._values['replan_end_error_m']
        error = plan.predicted_final_error
        if (end_threshold > 0.0 and error > end_threshold and
                mission_end - (now + self._lead_s()) >= self._values['min_replan_horizon_s'] and
                (refined is None or (refined[0] is not plan and error < 0.9 * refined[1]))):
            with self._lock:
                self._end_error_replanned = (plan, error)
            self._start_replan(f'plan ends {error:.2f} m from the goal')

    def _distance_to_goal(self) -> float:
        with self._lock:
            odometry, goal = self._odometry, self._goal
        if odometry is None or goal is None:
            return math.nan
        return float(np.linalg.norm(odometry[1][:2] - goal[:2]))

    def _set_mode(self, mode: str, reason: str) -> None:
        with self._lock:
            changed = mode != self._mode or reason != self._reason
            self._mode, self._reason = mode, reason
            if mode != 'planning' and not self._replan_active:
                self._progress = {}
        if changed:
            log = self.get_logger().error if mode == 'failed' else self.get_logger().info
            log(f'status {mode}: {reason}')
            self._publish_status(force=True)

    def _publish_status(self, force: bool = False) -> None:
        wall = time.monotonic()
        with self._lock:
            if not force and wall - self._last_status_wall < 1.0 / self._values[
                    'status_rate_hz']:
                return
            self._last_status_wall = wall
            payload = {'state': self._mode, 'reason': self._reason,
                       'faults': [self._faults.kind(i) for i in range(self._n)],
                       'plan_start_s': self._plan_start_s, 'replans': self._replans,
                       'replanning': self._replan_active or self._pending is not None,
                       'last_replan_reason': self._last_replan_reason, **self._progress}
            plan = self._plan
        payload['time_s'] = self._now_s()
        payload['distance_to_goal_m'] = self._distance_to_goal()
        if plan is not None:
            payload['selected_rank'] = plan.selected_rank
            payload['plan_time_s'] = payload['time_s'] - self._plan_start_s
        self._status_pub.publish(conversions.json_msg(payload))

    def _publish_plan(self, plan: RecoveryPlan, start_s: float) -> None:
        setup = plan.setup
        payload = {'start_time_s': start_s, 'dt_s': setup.dt, 'horizon_s': setup.horizon,
                   'fourier_order': setup.basis_order, 'target': list(setup.target),
                   'thrusters': list(self._vehicle.thruster_names),
                   'driven': list(setup.driven), 'start_state': list(setup.start),
                   'basis_horizon_s': setup.basis.horizon, 'basis_offset_s': setup.basis_offset,
                   'setpoints': plan.setpoints.tolist(), **plan.summary()}
        self._plan_pub.publish(conversions.json_msg(payload))
        path = Path()
        path.header.frame_id = conversions.WORLD_FRAME
        path.header.stamp = self.get_clock().now().to_msg()
        for k, state in enumerate(plan.predicted_states):
            pose = PoseStamped()
            pose.header.frame_id = conversions.WORLD_FRAME
            stamp_ns = int((start_s + k * setup.dt) * 1e9)
            pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(stamp_ns, 10 ** 9)
            position = state[dynamics.STATE_POSITION]
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (
                float(v) for v in position)
            q = state[dynamics.STATE_QUATERNION]
            pose.pose.orientation.w, pose.pose.orientation.x, pose.pose.orientation.y, \
                pose.pose.orientation.z = (float(v) for v in q)
            path.poses.append(pose)
        self._path_pub.publish(path)

    def warm_up(self) -> None:
        """Compile (or load from cache) the rollout kernel now, not on the first fault."""
        setup = RolloutSetup(self._vehicle, FaultState.with_dead(self._n, [0]),
                             tuple(np.concatenate([np.zeros(3), [1.0, 0, 0, 0],
                                                   np.zeros(6 + self._n)])), (1.0, 0.0))
        batched_rollout(setup, np.zeros((2, setup.parameter_count)))

    def destroy_node(self) -> None:
        """Cancel a running search before the node goes."""
        self._cancel_job()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Run the node until SIGINT or an external shutdown, then shut down in order."""
    spin_node(RecoveryNode, args, before_spin=lambda node: node.warm_up())


if __name__ == '__main__':
    main()
