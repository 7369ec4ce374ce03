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
The recovery's lifecycle as a ROS-free state machine, driven by timed events.

Inputs are events with the time they happen on the node clock: a fault set, odometry, a goal,
new parameter values, a plan computed (or failed), and tick(now). Outputs are the thruster
command of each tick, the status, the plans that take over (to publish), log lines, and
requests to compute a plan. The computation itself is injected: the executive hands out a
PlanRequest whose run() does the whole recovery computation from immutable snapshots, so the
recovery node runs it in a worker thread while a simulated flight or a test runs it in line.
The executive keeps no thread and no lock of its own: its caller serialises the calls.

Modes: idle (all healthy: no setpoints), waiting (a fault, but no odometry or goal yet),
planning (holding: zero horizontal thrust and the depth hold, while the first plan is
computed), executing, done (the plan's horizon is over: zeros), failed (the fault set leaves
the vehicle unsteerable, or the computation raised: zeros, with the reason).

Lifecycle, as recovery_node.py documented it before the executive took it over:
- A new fault set plans from scratch: the plan starts at t0 = now + lead, from the state the
  planning model predicts for t0 under the hold; lead = deadline_s + start_margin_s of wall
  time, times the node clock's rate (sim time may run faster than the wall).
- While a plan runs, three triggers replan from the odometry (the running plan keeps flying
  until the new one takes over on the running plan's step grid, from the state predicted
  under the running plan: bumpless): a period, the vehicle off the predicted path, the plan
  predicted to end off the goal (once per plan, and only while it gains 10 %). A failed replan
  leaves the running plan on and backs off for one lead time.
- A refined estimate of a thruster that is already faulty (efficiency or stuck command moving,
  partial becoming stuck) does not restart the recovery: the running plan is predicted under
  the new estimate, and only if that moves its final position by more than the deviation
  threshold is it replanned, warm, without a new hold. A thruster that newly fails starts a
  fresh plan (with a hold), since the running plan's thrusters are no longer what it assumed.
- A new goal while a plan runs is taken up by a replan (no hold); after done, by a new plan.
- A plan that arrives for a cancelled job is dropped; one that arrives after its start time
  starts at once (it is late, the log says by how much).
- From the fault on, a Kalman filter (core/disturbance.py) estimates the water current from
  the odometry against the planning model under the commands the executive gave. Once its
  standard deviation is below CURRENT_TRUST_STD on both axes, every new plan and replan is
  computed in that current (start prediction, plan, feedback strategies and the centre of
  the robustness runs' current draws); the status says what it is.
"""

import dataclasses
from dataclasses import dataclass, field
import math
import threading
from typing import Any, Callable

from auv_fault_recovery.core import dynamics
from auv_fault_recovery.core import portfolio
from auv_fault_recovery.core.disturbance import CurrentEstimator
from auv_fault_recovery.core.faults import FaultState
from auv_fault_recovery.core.feedback import FeedbackGains, PlanarAllocation
from auv_fault_recovery.core.planner import plan_recovery, PlannerSettings, RecoveryInfeasible, \
    RecoveryPlan
from auv_fault_recovery.core.receding_horizon import continued_setup, on_refined_faults, \
    PlanLibrary, predict_under_plan, remaining_horizon, shifted_warm_start
from auv_fault_recovery.core.recovery_parameters import default_values
from auv_fault_recovery.core.rollout import batched_rollout, hold_commands, RolloutSetup, \
    simulate_step
from auv_fault_recovery.core.search import SearchProgress, SearchSettings
from auv_fault_recovery.core.uncertainty import UncertaintyModel
from auv_fault_recovery.core.vehicle import VehicleConfig
import numpy as np

MODES = ('idle', 'waiting', 'planning', 'executing', 'done', 'failed')
# Strategies that fly no open-loop candidate of the DE plan (portfolio: re-allocation feedback,
# the NMPC peer): their plan request runs a token search (one generation, no refinement, no
# feedback seed), which keeps the plan's setup, table and checks; a campaign's re-allocation
# flight spent 3.7 s of CPU on a search it threw away.
SEARCH_FREE_STRATEGIES = ('reallocation', 'mpc')
# The estimate is used once its std is below this on both axes: the robustness runs' current
# draws (uncertainty_current_std, 0.03 m/s) cover what is left; before that, 0 (its prior).
CURRENT_TRUST_STD = 0.02

Planner = Callable[..., RecoveryPlan]
"""plan(setup, settings, cancel=, progress=, initial=) -> plan; planner.plan_recovery's form."""


@dataclass(frozen=True)
class ExecutiveSettings:
    """The recovery's settings, from one full, checked set of parameter values."""

    planner: PlannerSettings
    setup_args: tuple            # (name, value) pairs for RolloutSetup
    deadline_s: float
    start_margin_s: float
    replan_period_s: float
    replan_deviation_m: float
    replan_end_error_m: float
    min_replan_horizon_s: float
    warm_start: bool
    strategy: str
    uncertainty: UncertaintyModel = UncertaintyModel()
    portfolio_mpc: bool = False

    @property
    def searches_policies(self) -> bool:
        """Return False for a strategy that flies no DE policy (SEARCH_FREE_STRATEGIES)."""
        return self.strategy not in SEARCH_FREE_STRATEGIES

    @classmethod
    def from_values(cls, values: dict | None = None) -> 'ExecutiveSettings':
        """Return the settings of a parameter set (recovery_parameters.PARAMETERS names)."""
        v = {**default_values(), **(values or {})}
        search = SearchSettings(
            population_factor=v['population_factor'], islands=v['n_top'],
            mutation=(v['mutation_min'], v['mutation_max']), crossover=v['crossover'],
            max_generations=v['max_generations'], deadline_s=v['deadline_s'], seed=v['seed'])
        planner = PlannerSettings(
            search=search, top_n=v['n_top'], min_separation_m=v['min_separation_m'],
            noise_runs=v['noise_runs'], noise_std=v['noise_std'], noise_seed=v['seed'],
            alpha=v['alpha'], covariance_metric=v['covariance_metric'], near_m=v['near_m'],
            threads=v['threads'], refine=bool(v['refine']),
            feedback_seed=bool(v['feedback_seed']))
        setup_args = (('horizon', v['horizon_s']), ('dt', v['dt_s']),
                      ('velocity_weight', v['velocity_weight']),
                      ('tolerance', v['tolerance_m']), ('basis_order', v['fourier_order']))
        return cls(planner=planner, setup_args=setup_args, deadline_s=v['deadline_s'],
                   start_margin_s=v['start_margin_s'], replan_period_s=v['replan_period_s'],
                   replan_deviation_m=v['replan_deviation_m'],
                   replan_end_error_m=v['replan_end_error_m'],
                   min_replan_horizon_s=v['min_replan_horizon_s'],
                   warm_start=bool(v['warm_start']), strategy=v['strategy'],
                   uncertainty=UncertaintyModel(
                       damping_std=v['uncertainty_damping_std'],
                       thrust_std=v['uncertainty_thrust_std'],
                       added_mass_std=v['uncertainty_added_mass_std'],
                       current_std=v['uncertainty_current_std']),
                   portfolio_mpc=bool(v['portfolio_mpc']))

    @property
    def dt(self) -> float:
        """Return the planning step, s."""
        return dict(self.setup_args)['dt']


@dataclass
class ActivePlan:
    """A plan that flies (or will) from start_s on the node clock, whatever its strategy."""

    plan: RecoveryPlan
    start_s: float
    kind: str                 # 'plan', 'replan' or 'update': how it came to be
    realtime: bool = False    # an NMPC solves in a worker thread (the node), else in line
    _law: Any = field(default=None, repr=False)   # the feedback law, built on first use

    def close(self) -> None:
        """Stop what the plan's law runs in the background (an NMPC's solver thread)."""
        if self._law is not None and hasattr(self._law, 'close'):
            self._law.close()

    @property
    def end_s(self) -> float:
        """Return when its horizon ends, node clock."""
        return self.start_s + self.plan.setup.horizon

    def command(self, now: float, state: np.ndarray, hold: np.ndarray) -> np.ndarray | None:
        """
        Return the full command at `now` (hold = the safe hold's), or None past the horizon.

        Open loop: the command of the plan's step k, held over [t_k, t_k + dt) as the
        planning model holds it (sampling the continuous policy at the timer's phase instead
        would shift every step by up to one control period), on the driven thrusters, the
        hold on the others. Feedback: the law, from the odometry, on every thruster.
        """
        setup = self.plan.setup
        t = now - self.start_s
        if not 0.0 <= t < setup.horizon:
            return None
        if self.plan.strategy != 'open_loop':
            if self._law is None:
                options = {'asynchronous': True} if self.realtime and \
                    self.plan.strategy == 'mpc' else {}
                self._law = self.plan.feedback.controller(setup.vehicle, setup.faults,
                                                          **options)
            return self._law.command(t, state)
        k = min(setup.steps - 1, int(math.floor(t / setup.dt + 1e-9)))
        command = np.array(hold)
        command[list(setup.driven)] = self.plan.driven_commands(k * setup.dt)
        return command

    def predicted_position(self, now: float) -> np.ndarray:
        """Return the (x, y) the plan predicts for `now` (its end point after the horizon)."""
        states = self.plan.predicted_states
        k = int(round((now - self.start_s) / self.plan.setup.dt))
        return states[min(len(states) - 1, max(0, k)), :2]


def predict_flight(plan: RecoveryPlan, setup: RolloutSetup, state: np.ndarray,
                   plan_time: float, duration: float,
                   theta: np.ndarray | None = None) -> np.ndarray:
    """
    Return the state after `duration` s of flying `plan` from plan time `plan_time` on.

    setup: the plan's setup, or one with other faults (a refined estimate), with theta the
    plan's parameters on that setup's driven thrusters (receding_horizon.on_refined_faults;
    None: plan.theta). Open loop as receding_horizon.predict_under_plan; a feedback strategy
    with a fresh copy of its law. A plan_time < 0 (a state stamped before the plan took
    over: the latest odometry is up to a sample older than the node's control tick) is
    predicted from the plan's start.
    """
    plan_time = max(0.0, plan_time)
    if plan.strategy == 'open_loop':
        return predict_under_plan(setup, plan.theta if theta is None else theta, state,
                                  plan_time, duration)
    law = plan.feedback.controller(setup.vehicle, setup.faults)
    state = np.array(state, dtype=float)
    current = np.array(setup.current)
    for k in range(max(0, int(round(duration / setup.dt)))):
        command = law.command(plan_time + k * setup.dt, state)
        state = simulate_step(setup.vehicle, setup.faults, state, command, setup.dt,
                              current_ned=current)
    return state


@dataclass
class PlanRequest:
    """A recovery computation to run, in a worker thread or in line; see run()."""

    job: int
    kind: str                 # 'plan', 'replan' or 'update'
    start_s: float            # node clock time the plan takes over
    reason: str
    cancel: threading.Event
    compute: Callable[[threading.Event, Any], RecoveryPlan] = field(repr=False)
    searched: bool = True     # False: a token search (SEARCH_FREE_STRATEGIES)

    def run(self, progress: Callable[[SearchProgress], None] | None = None) -> RecoveryPlan:
        """Compute the plan (seconds of CPU); raises what the planner raises."""
        return self.compute(self.cancel, progress)


def same_failed_thrusters(old: FaultState, new: FaultState) -> bool:
    """Return True when the same thrusters are faulty in both (kinds or values may differ)."""
    return (old.thruster_count == new.thruster_count and not old.is_healthy and
            all((old.kind(i) == 'healthy') == (new.kind(i) == 'healthy')
                for i in range(old.thruster_count)))


def choose_strategy(plan: RecoveryPlan, settings: ExecutiveSettings) -> RecoveryPlan:
    """
    Return what flies, by the strategy setting, from the DE plan (paper's selection).

    paper: the covariance-selected policy, open loop; top1: the noiselessly best policy;
    auto: the robustness selection over the whole portfolio (core/portfolio.py);
    reallocation, tracking: the best of that kind by the same table.
    """
    if settings.strategy in ('paper', 'top1'):
        flown = plan if settings.strategy == 'paper' else select_top1(plan)
        return dataclasses.replace(flown, strategy_label=f'policy {flown.selected_rank}')
    kinds = (settings.strategy,)
    if settings.strategy == 'auto':
        kinds = portfolio.ALL_KINDS if settings.portfolio_mpc else portfolio.KINDS
    chosen = settings.planner
    outcome = portfolio.score_portfolio(plan, chosen.noise_runs, chosen.noise_std,
                                        chosen.noise_seed, chosen.alpha,
                                        chosen.covariance_metric, chosen.near_m, kinds,
                                        settings.uncertainty)
    return portfolio.fly_selection(plan, outcome)


def select_top1(plan: RecoveryPlan) -> RecoveryPlan:
    """Return the plan with the noiselessly best candidate (rank 1) flown instead."""
    if plan.selected_rank == 1:
        return plan
    recorded = batched_rollout(plan.setup, plan.candidate_thetas[:1], record=True)
    table = dataclasses.replace(plan.table, selected=0)
    return dataclasses.replace(plan, theta=plan.candidate_thetas[0].copy(),
                               setpoints=recorded.commands[0],
                               predicted_states=recorded.states[0], table=table)


class RecoveryExecutive:
    """The recovery lifecycle; see the module docstring. Not thread-safe: serialise calls."""

    def __init__(self, vehicle: VehicleConfig, settings: ExecutiveSettings | None = None,
                 planner: Planner = plan_recovery, library_size: int = 50) -> None:
        self.vehicle = vehicle
        self.settings = settings or ExecutiveSettings.from_values()
        self.planner = planner
        self.clock_rate = 1.0          # node-clock seconds per wall second (the node sets it)
        self.realtime = False          # the node sets it: an NMPC then solves off its thread
        self._n = vehicle.thruster_count
        self._library = PlanLibrary(capacity=library_size)
        self._odometry: tuple | None = None        # (stamp_s, state vector)
        self._goal: np.ndarray | None = None
        self._faults = FaultState.healthy(self._n)
        self._holds_position = True
        self.mode = 'idle'
        self.reason = self._idle_reason()
        self.mode_since_s = math.nan     # node-clock time of the event that set the mode
        self._job = 0
        self._cancel: threading.Event | None = None
        self._active: ActivePlan | None = None
        self._pending: ActivePlan | None = None    # a finished replan, until it takes over
        self._replan_active = False
        self._replans = 0
        self._last_replan_s = math.nan
        self._last_replan_reason = ''
        self._replan_retry_s = -math.inf
        self._end_error_replanned: tuple | None = None    # (plan, its predicted final error)
        self._fault_update_checked: FaultState | None = None
        self._check_failure = ''
        self._mission_end_s = math.nan
        self._first_start_s = math.nan
        self._hold_depth = math.nan
        self._progress: dict = {}
        self._requests: list = []
        self._outbox: list = []
        self._estimator: CurrentEstimator | None = None
        self._last_command: np.ndarray | None = None

    # Outputs for the caller -------------------------------------------------------------
    def take_requests(self) -> list:
        """Return and forget the plan requests made since the last call."""
        requests, self._requests = self._requests, []
        return requests

    def take_events(self) -> list:
        """
        Return and forget what happened since the last call, oldest first.

        Each is a tuple: ('log', level, text) with level info, warn or error;
        ('status',) when the mode or reason changed; ('plan', ActivePlan) when a plan is
        adopted (the first plan when it is ready, a replan when it takes over).
        """
        events, self._outbox = self._outbox, []
        return events

    @property
    def active(self) -> ActivePlan | None:
        """Return the plan flying now (or about to), if any."""
        return self._active

    @property
    def library(self) -> PlanLibrary:
        """Return the plans kept for warm starts (the node loads a plan library file in)."""
        return self._library

    @property
    def faults(self) -> FaultState:
        """Return the fault set the executive acts on."""
        return self._faults

    def lead_s(self) -> float:
        """Return node-clock seconds from now until a plan requested now takes over."""
        return (self.settings.deadline_s + self.settings.start_margin_s) * self.clock_rate

    def busy(self) -> bool:
        """Return True while a replan is computed or waits to take over."""
        return self._replan_active or self._pending is not None

    # Input events -----------------------------------------------------------------------
    def on_settings(self, settings: ExecutiveSettings) -> None:
        """Take new settings; a computation already running keeps the ones it started with."""
        self.settings = settings

    def on_odometry(self, now: float, state: np.ndarray) -> None:
        """Take a measured state (rotor entries unknown: zero) at node time `now`."""
        first = self._odometry is None
        self._odometry = (now, np.array(state, dtype=float))
        if self._estimator is not None and self._last_command is not None:
            self._estimator.update(now, self._odometry[1], self._last_command)
        if first and self.mode == 'waiting':
            self._start_planning(now)
        elif first and self.mode == 'idle':
            self._set_mode('idle', self._idle_reason(), now)

    def on_goal(self, now: float, goal: np.ndarray) -> None:
        """Take the goal (x, y, z) NED."""
        self._goal = np.array(goal, dtype=float)
        self._log('info', f'goal ({goal[0]:.2f}, {goal[1]:.2f}, {goal[2]:.2f}) m NED')
        if self.mode == 'idle':
            self._set_mode('idle', self._idle_reason(), now)
        elif self.mode == 'waiting' or (self.mode == 'done' and not self._faults.is_healthy):
            self._start_planning(now)       # (a running plan takes it up in _check_replan)

    def on_faults(self, now: float, faults: FaultState) -> None:
        """Take the isolated fault set."""
        if faults == self._faults:
            return
        old, self._faults = self._faults, faults
        kinds = {self.vehicle.thruster_names[i]: faults.kind(i) for i in range(self._n)
                 if faults.kind(i) != 'healthy'}
        self._log('warn', f'fault set changed: {kinds or "all healthy"}')
        # Whether the vehicle can stop on a point at all: not when a stuck thruster pushes
        # across the only direction the thrusters left can push (the sway thruster stuck).
        # Then every strategy circles the goal (0.2 to 0.9 m off in the scenario matrix) and
        # reaches it only in passing; the operator should know that before trusting a hold.
        holds = PlanarAllocation(self.vehicle, faults, FeedbackGains().rcond).holds_position
        if not holds and self._holds_position:
            self._log('warn', 'no thruster left can oppose the stuck thrust in the plane: the '
                      'vehicle cannot stop on the goal and will circle near it')
        self._holds_position = holds
        if faults.is_healthy:
            self._cancel_job()
            self._estimator = None
            self._set_mode('idle', self._idle_reason(), now)
            return
        if self._estimator is None:
            self._estimator = CurrentEstimator(self.vehicle, faults)
        else:
            self._estimator.set_faults(faults)
        if same_failed_thrusters(old, faults) and self.mode in ('planning', 'executing'):
            # A refinement of what is already known: no new hold. The running plan (or the
            # first plan, once it is ready) is checked against the new estimate in tick().
            self._log('info', 'fault estimate refined: the running recovery goes on and is '
                      'checked against it')
            return
        self._start_planning(now)

    def on_progress(self, job: int, report: SearchProgress) -> None:
        """Take a progress report of the search of `job`."""
        if job == self._job:
            self._progress = {'generation': report.generation, 'best_cost': report.best_cost,
                              'evaluations': report.evaluations,
                              'elapsed_s': report.elapsed_s}

    def on_plan_result(self, now: float, request: PlanRequest, plan: RecoveryPlan | None,
                       failure: str = '') -> None:
        """Take the outcome of a request: a plan, or None with the failure's reason."""
        if request.job != self._job or request.cancel.is_set():
            return      # superseded by a newer fault set; that job reports
        kind = request.kind
        if kind in ('replan', 'update'):
            self._replan_active = False
            if plan is None:
                if failure.startswith('infeasible'):
                    self._cancel_job()
                    self._set_mode('failed', failure, now)
                    return
                self._last_replan_reason = f'replan failed: {failure}'
                self._replan_retry_s = request.start_s
                self._log('warn', f'replan failed, the running plan goes on: {failure}')
                self._outbox.append(('status',))
                return
            self._pending = ActivePlan(plan, request.start_s, kind, self.realtime)
        else:
            if plan is None:
                self._set_mode('failed', failure, now)
                return
            self._active = ActivePlan(plan, request.start_s, kind, self.realtime)
            self._end_error_replanned = None
            self._mission_end_s = request.start_s + plan.setup.horizon
            if request.searched:        # a token search's policy would only mislead a warm start
                self._library.add(plan.setup, plan.theta)
        late = now - request.start_s
        self._log('info', f'{kind} ready: selected rank {plan.selected_rank} of '
                  f'{len(plan.table.candidates)}, {plan.generations} generations '
                  f'({plan.stop_reason}), {plan.timings["total_s"]:.2f} s, predicted final '
                  f'error {plan.predicted_final_error:.3f} m' +
                  (f'; {late:.2f} s late on the predicted start' if late > 0 else ''))
        if kind == 'plan':
            self._outbox.append(('plan', self._active))
            self._set_mode('executing', f'plan starts at t = {request.start_s:.2f} s', now)

    def tick(self, now: float) -> np.ndarray | None:
        """Return the thruster command for `now`, or None when nothing is to be commanded."""
        if self._pending is not None and now >= self._pending.start_s:
            if self._active is not None:
                self._active.close()
            self._active, self._pending = self._pending, None
            self._replans += 1
            self._outbox.append(('plan', self._active))
        command = self._command(now)
        self._last_command = command
        return command

    def _command(self, now: float) -> np.ndarray | None:
        if self.mode == 'idle':
            return None
        command = np.zeros(self._n)
        odometry = self._odometry
        if self.mode in ('planning', 'executing') and odometry is not None:
            command = hold_commands(self.vehicle, self._faults, odometry[1], self._hold_depth)
        active = self._active
        if self.mode == 'executing' and active is not None:
            flown = None if odometry is None else active.command(now, odometry[1], command)
            if flown is None and now - active.start_s >= active.plan.setup.horizon and \
                    not self.busy():
                self._set_mode('done', f'plan finished; distance to goal '
                               f'{self.distance_to_goal():.3f} m', now)
                return np.zeros(self._n)
            if flown is not None:
                command = flown
                if not self.busy():
                    self._guarded_check_replan(now, active)
        return command

    def _guarded_check_replan(self, now: float, active: ActivePlan) -> None:
        # The check only decides whether to plan again: where it fails (a prediction it cannot
        # make), the running plan flies on and the failure is logged, once per message. An
        # exception here would leave the control tick, and the node with it (it did once, a
        # prediction from a negative plan time; predict_flight).
        try:
            self._check_replan(now, active)
        except Exception as error:  # noqa: B902 - the running plan must outlive the check
            text = f'replan check failed, the running plan goes on: {type(error).__name__}: ' \
                f'{error}'
            if text != self._check_failure:
                self._check_failure = text
                self._log('error', text)

    # Status -----------------------------------------------------------------------------
    def distance_to_goal(self) -> float:
        """Return the horizontal distance of the last odometry to the goal, m (NaN unknown)."""
        if self._odometry is None or self._goal is None:
            return math.nan
        return float(np.linalg.norm(self._odometry[1][:2] - self._goal[:2]))

    def status(self, now: float) -> dict:
        """Return the status as a JSON-friendly dict."""
        payload = {'state': self.mode, 'reason': self.reason, 'since_s': self.mode_since_s,
                   'faults': [self._faults.kind(i) for i in range(self._n)],
                   'plan_start_s': self._first_start_s, 'replans': self._replans,
                   'replanning': self.busy(), 'last_replan_reason': self._last_replan_reason,
                   **self._progress, 'time_s': now,
                   'distance_to_goal_m': self.distance_to_goal(),
                   'current_estimate_ned': self.current_estimate().tolist(),
                   'holds_position': self._holds_position}
        if self._estimator is not None:
            payload['current_std_ned'] = self._estimator.std.tolist()
        if self._active is not None:
            payload['selected_rank'] = self._active.plan.selected_rank
            payload['plan_time_s'] = now - self._first_start_s
            payload['strategy'] = self._active.plan.strategy
            payload['strategy_label'] = self._active.plan.strategy_label
        return payload

    def current_estimate(self) -> np.ndarray:
        """Return the current the plans assume, NED m/s: the trusted estimate, else 0."""
        estimator = self._estimator
        if estimator is None or np.any(estimator.std[:2] > CURRENT_TRUST_STD):
            return np.zeros(3)
        return estimator.current_ned

    # Planning ---------------------------------------------------------------------------
    def _log(self, level: str, text: str) -> None:
        self._outbox.append(('log', level, text))

    def _idle_reason(self) -> str:
        # Says whether a fault would start a plan at once: an operator (or a test) reads it in
        # recovery/status before injecting or trusting a fault.
        missing = [name for name, value in (('odometry', self._odometry), ('goal', self._goal))
                   if value is None]
        if missing:
            return f'all thrusters healthy; no {" or ".join(missing)} yet'
        return 'all thrusters healthy; ready (odometry and goal received)'

    def _set_mode(self, mode: str, reason: str, now: float) -> None:
        if mode != self.mode:
            self.mode_since_s = now
        changed = mode != self.mode or reason != self.reason
        self.mode, self.reason = mode, reason
        if mode != 'planning' and not self._replan_active:
            self._progress = {}
        if changed:
            self._log('error' if mode == 'failed' else 'info', f'status {mode}: {reason}')
            self._outbox.append(('status',))

    def _cancel_job(self) -> None:
        self._job += 1
        if self._cancel is not None:
            self._cancel.set()
        self._cancel = None
        for plan in (self._active, self._pending):
            if plan is not None:
                plan.close()
        self._active = None
        self._pending = None
        self._replan_active = False
        self._fault_update_checked = None

    def _setup_args(self) -> dict:
        return dict(self.settings.setup_args)

    def _plan_with(self, settings: ExecutiveSettings) -> Callable:
        """Return the planner call for a strategy setting (a snapshot for the worker)."""
        planner = self.planner
        planner_settings = settings.planner
        if not settings.searches_policies:
            planner_settings = dataclasses.replace(
                planner_settings, refine=False, feedback_seed=False,
                search=dataclasses.replace(planner_settings.search, max_generations=1))

        def plan(setup, cancel, progress, initial):
            result = planner(setup, planner_settings, cancel=cancel, progress=progress,
                             initial=initial)
            return choose_strategy(result, settings)
        return plan

    def _request(self, now: float, kind: str, start_s: float, reason: str,
                 prepare: Callable[[], tuple]) -> None:
        plan = self._plan_with(self.settings)

        def compute(cancel: threading.Event, progress) -> RecoveryPlan:
            setup, initial = prepare()
            return plan(setup, cancel, progress, initial)

        self._requests.append(PlanRequest(
            self._job, kind, start_s, reason, self._cancel, compute,
            searched=self.settings.searches_policies))

    def _start_planning(self, now: float) -> None:
        """Plan from scratch for a new fault set; hold meanwhile."""
        self._cancel_job()
        self._cancel = threading.Event()
        faults = self._faults
        if self._odometry is None or self._goal is None:
            missing = 'odometry' if self._odometry is None else 'goal'
            self._set_mode('waiting', f'fault set {faults.signature()}: waiting for {missing}',
                           now)
            return
        stamp, state = self._odometry
        goal = self._goal
        start_s = now + self.lead_s()
        self._hold_depth = float(state[2])
        self._first_start_s = start_s
        self._replans = 0
        self._mission_end_s = math.nan
        setup_args = {**self._setup_args(), 'current': tuple(self.current_estimate())}
        vehicle, library, warm = self.vehicle, self._library, self.settings.warm_start

        def prepare() -> tuple:
            start = predict_hold(vehicle, faults, state, start_s - stamp, setup_args['dt'],
                                 setup_args['current'])
            # The plan holds the depth measured at the fault, as the depth hold does.
            start[2] = state[2]
            setup = RolloutSetup(vehicle, faults, tuple(start), tuple(goal[:2]), **setup_args)
            initial = library.lookup(setup) if warm else None
            return setup, initial if initial is not None and len(initial) else None

        self._set_mode('planning', f'fault set {faults.signature()}', now)
        self._request(now, 'plan', start_s, 'new fault set', prepare)

    def _start_replan(self, now: float, reason: str, kind: str = 'replan') -> None:
        """Plan again from the odometry while the running plan keeps flying (bumpless)."""
        active, (stamp, state) = self._active, self._odometry
        plan, plan_start = active.plan, active.start_s
        self._replan_active = True
        self._last_replan_reason = reason
        self._last_replan_s = now
        # On the running plan's step grid, where the commands switch (floor(t / dt)).
        dt = plan.setup.dt
        switch_s = plan_start + math.ceil((now + self.lead_s() - plan_start) / dt - 1e-9) * dt
        goal, mission_end, faults = self._goal, self._mission_end_s, self._faults
        setup_args, warm = self._setup_args(), self.settings.warm_start
        current = tuple(self.current_estimate())
        min_horizon = self.settings.min_replan_horizon_s

        def prepare() -> tuple:
            old = plan.setup
            measured = np.array(state)
            measured[dynamics.STATE_ROTOR_OFFSET:] = 0.0
            # The running plan as it will fly: in the current as now estimated, and on the
            # refined fault estimate where that is all that changed.
            flown, theta = on_refined_faults(old.with_changes(current=current), plan.theta,
                                             faults)
            start = predict_flight(plan, flown, measured, stamp - plan_start,
                                   switch_s - stamp, theta)
            start[2] = old.start[2]
            horizon = remaining_horizon(mission_end - plan_start, switch_s - plan_start,
                                        setup_args['dt'], min_horizon)
            # The new plan continues the running plan's policy time on its basis, so the
            # running plan, shifted, is exactly one of the starting candidates.
            shift = switch_s - plan_start
            changes = {**setup_args, 'horizon': horizon, 'current': current}
            if faults != old.faults:
                changes['faults'] = faults
            setup = continued_setup(old, shift, start=tuple(start), target=tuple(goal[:2]),
                                    **changes)
            initial = shifted_warm_start(old, plan.theta, shift, setup)[None] if warm else None
            return setup, initial

        self._log('info', f'replanning ({reason}): the new plan takes over at t = '
                  f'{switch_s:.2f} s')
        self._outbox.append(('status',))
        self._request(now, kind, switch_s, reason, prepare)

    def _check_replan(self, now: float, active: ActivePlan) -> None:
        """Start a replan: a refined fault, the period, the path, the plan off the goal."""
        settings = self.settings
        if not now < self._mission_end_s or now < self._replan_retry_s:
            return
        if active.plan.setup.faults != self._faults and \
                self._fault_update_checked != self._faults:
            self._fault_update_checked = self._faults
            moved = self._fault_update_effect(now, active)
            threshold = settings.replan_deviation_m or settings.replan_end_error_m
            if moved > threshold:
                reason = f'fault estimate moves the end by {moved:.2f} m' \
                    if math.isfinite(moved) else \
                    'fault estimate refined (no odometry to predict its effect from)'
                self._start_replan(now, reason, kind='update')
                return
            self._log('info', f'fault estimate moves the end by {moved:.3f} m: no replan')
        if np.linalg.norm(np.array(active.plan.setup.target) - self._goal[:2]) > 1e-6:
            self._start_replan(now, 'new goal')
            return
        if active.plan.strategy == 'mpc':
            return      # it re-solves every resolve_period_s from the odometry itself
        period = settings.replan_period_s
        first_start = self._mission_end_s - (active.plan.setup.horizon
                                             if self._replans == 0 else math.nan)
        last = self._last_replan_s
        since = now - (last if math.isfinite(last) else first_start)
        if period > 0.0 and since >= period:
            self._start_replan(now, 'period')
            return
        threshold = settings.replan_deviation_m
        if threshold > 0.0 and self._odometry is not None:
            deviation = float(np.linalg.norm(self._odometry[1][:2] -
                                             active.predicted_position(now)))
            if deviation > threshold:
                self._start_replan(now, f'deviation {deviation:.2f} m')
                return
        # A plan predicted to miss the goal (the search ran out of time) is refined while it
        # flies; never in its last min_replan_horizon_s, so it does not extend the mission.
        # Once per plan, and only while each refinement gains at least 10 %: a goal the search
        # cannot get closer to does not keep a core busy for the whole mission.
        end_threshold = settings.replan_end_error_m
        error = active.plan.predicted_final_error
        refined = self._end_error_replanned
        if (end_threshold > 0.0 and error > end_threshold and
                self._mission_end_s - (now + self.lead_s()) >= settings.min_replan_horizon_s
                and (refined is None or (refined[0] is not active.plan and
                                         error < 0.9 * refined[1]))):
            self._end_error_replanned = (active.plan, error)
            self._start_replan(now, f'plan ends {error:.2f} m from the goal')

    def _fault_update_effect(self, now: float, active: ActivePlan) -> float:
        """Return how far the new fault estimate moves the running plan's end point, m."""
        if self._odometry is None:
            return math.inf
        stamp, state = self._odometry
        plan = active.plan
        measured = np.array(state)
        measured[dynamics.STATE_ROTOR_OFFSET:] = 0.0
        left = active.end_s - stamp
        if left <= 0.0:
            return 0.0
        ends = []
        for faults in (plan.setup.faults, self._faults):
            setup, theta = on_refined_faults(plan.setup, plan.theta, faults)
            ends.append(predict_flight(plan, setup, measured, stamp - active.start_s,
                                       left, theta)[:2])
        return float(np.linalg.norm(ends[1] - ends[0]))


def predict_hold(vehicle: VehicleConfig, faults: FaultState, state: np.ndarray,
                 duration_s: float, dt: float, current_ned=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Return the state after `duration_s` of the safe hold, by the planning model."""
    z_ref = float(state[2])
    state = np.array(state, dtype=float)
    current = np.array(current_ned, dtype=float)
    for _ in range(max(0, int(round(duration_s / dt)))):
        state = simulate_step(vehicle, faults, state,
                              hold_commands(vehicle, faults, state, z_ref), dt,
                              current_ned=current)
    return state


def run_request(executive: RecoveryExecutive, request: PlanRequest, now: float,
                progress: Callable[[SearchProgress], None] | None = None) -> tuple:
    """
    Run a request in line; return (plan or None, failure) as the node's worker reports them.

    RecoveryInfeasible becomes 'infeasible: ...'; any other exception 'planning error: ...'.
    """
    try:
        return request.run(progress), ''
    except RecoveryInfeasible as error:
        return None, f'infeasible: {error}'
    except Exception as error:  # noqa: B902 - the caller must outlive any planning failure
        return None, f'planning error: {type(error).__name__}: {error}'
