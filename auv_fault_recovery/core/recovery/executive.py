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

Modes (events.Mode): idle (all healthy: no setpoints), waiting (a fault, but no odometry or goal
yet), planning (holding: zero horizontal thrust and the depth hold, while the first plan is
computed), executing, done (the plan's horizon is over: zeros), failed (the computation raised:
zeros, with the reason; or the fault set leaves the vehicle unsteerable, said at once with the
lost directions, and the fallback of `infeasible_action` flies: fallback.py).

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
- From the fault on, a Kalman filter (core/estimation/disturbance.py) estimates the water current
  from the odometry against the planning model under the commands the executive gave. Once its
  standard deviation is below CURRENT_TRUST_STD on both axes, every new plan and replan is
  computed in that current (start prediction, plan, feedback strategies and the centre of
  the robustness runs' current draws); the status says what it is.
- An NMPC plan (strategy mpc; auto's pick where nothing can hold position, mpc_unholdable; or
  the portfolio's with portfolio_mpc) re-solves from the odometry itself, to the mission end,
  in its plan's current (mpc.py says why); it is replanned only for a new goal or a refined
  fault estimate (a new controller).
"""

import dataclasses
import math
import threading
from typing import Callable

from auv_fault_recovery.core.control import FeedbackGains, PlanarAllocation, StrategyKind
from auv_fault_recovery.core.estimation import CurrentEstimator
from auv_fault_recovery.core.model import dynamics, FaultState, VehicleConfig
from auv_fault_recovery.core.planning import continued_setup, on_refined_faults, plan_recovery, \
    PlanLibrary, RecoveryPlan, remaining_horizon, SearchProgress, shifted_warm_start
from auv_fault_recovery.core.recovery.events import Event, LogEvent, LogLevel, Mode, \
    PlanAdopted, StatusChanged
from auv_fault_recovery.core.recovery.executive_settings import choose_strategy, \
    ExecutiveSettings, Planner
from auv_fault_recovery.core.recovery.fallback import Fallback, unsteerable_reason
from auv_fault_recovery.core.recovery.plans import ActivePlan, PlanKind, PlanRequest, \
    predict_flight, predict_hold, same_failed_thrusters
from auv_fault_recovery.core.sim import hold_commands, RolloutSetup
import numpy as np

# The estimate is used once its std is below this on both axes: the robustness runs' current
# draws (uncertainty_current_std, 0.03 m/s) cover what is left; before that, 0 (its prior).
CURRENT_TRUST_STD = 0.02


class RecoveryExecutive:
    """The recovery lifecycle; see the module docstring. Not thread-safe: serialise calls."""

    def __init__(self, vehicle: VehicleConfig, settings: ExecutiveSettings | None = None,
                 planner: Planner = plan_recovery, library_size: int = 50,
                 clock_rate: Callable[[], float] = lambda: 1.0,
                 realtime: bool = False) -> None:
        """
        Build the executive with everything it needs.

        clock_rate: node-clock seconds per wall second, asked when a plan's lead time is
        computed (sim time may run faster than the wall; the node measures it). realtime: an
        NMPC strategy solves in a worker thread (the node) instead of in line (a flight, a test).
        """
        self.vehicle = vehicle
        self.settings = settings or ExecutiveSettings.from_values()
        self.planner = planner
        self._clock_rate = clock_rate
        self.realtime = bool(realtime)
        self._n = vehicle.thruster_count
        self._library = PlanLibrary(capacity=library_size)
        self._odometry: tuple | None = None        # (stamp_s, state vector)
        self._goal: np.ndarray | None = None
        self._faults = FaultState.healthy(self._n)
        self._holds_position = True
        self.mode = Mode.IDLE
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
        self._fallback: Fallback | None = None    # flown while no recovery is possible
        self._progress: dict = {}
        self._requests: list[PlanRequest] = []
        self._outbox: list[Event] = []
        self._estimator: CurrentEstimator | None = None
        self._last_command: np.ndarray | None = None

    # Outputs for the caller -------------------------------------------------------------
    def take_requests(self) -> list[PlanRequest]:
        """Return and forget the plan requests made since the last call."""
        requests, self._requests = self._requests, []
        return requests

    def take_events(self) -> list[Event]:
        """
        Return and forget what happened since the last call, oldest first.

        Each is an events.Event: LogEvent (level, text); StatusChanged when the mode or
        reason changed; PlanAdopted (the ActivePlan) when a plan is adopted (the first plan
        when it is ready, a replan when it takes over).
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
        return (self.settings.deadline_s + self.settings.start_margin_s) * self._clock_rate()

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
        if first and self.mode == Mode.WAITING:
            self._start_planning(now)
        elif first and self.mode == Mode.IDLE:
            self._set_mode(Mode.IDLE, self._idle_reason(), now)

    def on_goal(self, now: float, goal: np.ndarray) -> None:
        """Take the goal (x, y, z) NED."""
        self._goal = np.array(goal, dtype=float)
        self._log(LogLevel.INFO, f'goal ({goal[0]:.2f}, {goal[1]:.2f}, {goal[2]:.2f}) m NED')
        if self.mode == Mode.IDLE:
            self._set_mode(Mode.IDLE, self._idle_reason(), now)
        elif self.mode == Mode.WAITING or (self.mode == Mode.DONE and not self._faults.is_healthy):
            self._start_planning(now)       # (a running plan takes it up in _check_replan)

    def on_faults(self, now: float, faults: FaultState) -> None:
        """Take the isolated fault set."""
        if faults == self._faults:
            return
        old, self._faults = self._faults, faults
        kinds = {self.vehicle.thruster_names[i]: faults.kind(i) for i in range(self._n)
                 if faults.kind(i) != 'healthy'}
        self._log(LogLevel.WARN, f'fault set changed: {kinds or "all healthy"}')
        # Whether the vehicle can stop on a point at all: not when a stuck thruster pushes
        # across the only direction the thrusters left can push (the sway thruster stuck);
        # the operator should know that before trusting a hold.
        holds = PlanarAllocation(self.vehicle, faults, FeedbackGains().rcond).holds_position
        if not holds and self._holds_position:
            self._log(LogLevel.WARN, 'no thruster left can oppose the stuck thrust in the plane: '
                      'the vehicle cannot stop on the goal and will circle near it')
        self._holds_position = holds
        if faults.is_healthy:
            self._cancel_job()
            self._estimator = None
            self._fallback = None
            self._set_mode(Mode.IDLE, self._idle_reason(), now)
            return
        if self._estimator is None:
            self._estimator = CurrentEstimator(self.vehicle, faults)
        else:
            self._estimator.set_faults(faults)
        if same_failed_thrusters(old, faults) and self.mode in (Mode.PLANNING, Mode.EXECUTING):
            # A refinement of what is already known: no new hold. The running plan (or the
            # first plan, once it is ready) is checked against the new estimate in tick().
            self._log(LogLevel.INFO, 'fault estimate refined: the running recovery goes on and is '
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
        if kind in (PlanKind.REPLAN, PlanKind.UPDATE):
            self._replan_active = False
            if plan is None and failure.startswith('infeasible'):
                self._fail(now, failure)
                return
            if plan is None:
                self._last_replan_reason = f'replan failed: {failure}'
                self._replan_retry_s = request.start_s
                self._log(LogLevel.WARN, f'replan failed, the running plan goes on: {failure}')
                self._outbox.append(StatusChanged())
                return
            self._pending = ActivePlan(plan, request.start_s, kind, self.realtime)
        else:
            if plan is None:
                self._fail(now, failure)
                return
            self._active = ActivePlan(plan, request.start_s, kind, self.realtime)
            self._end_error_replanned = None
            self._mission_end_s = request.start_s + plan.setup.horizon
            if request.searched:        # a token search's policy would only mislead a warm start
                self._library.add(plan.setup, plan.theta)
        late = now - request.start_s
        self._log(LogLevel.INFO, f'{kind} ready: selected rank {plan.selected_rank} of '
                  f'{len(plan.table.candidates)}, {plan.generations} generations '
                  f'({plan.stop_reason}), {plan.timings["total_s"]:.2f} s, predicted final '
                  f'error {plan.predicted_final_error:.3f} m' +
                  (f'; {late:.2f} s late on the predicted start' if late > 0 else ''))
        if kind == PlanKind.PLAN:
            self._outbox.append(PlanAdopted(self._active))
            self._set_mode(Mode.EXECUTING, f'plan starts at t = {request.start_s:.2f} s', now)

    def tick(self, now: float) -> np.ndarray | None:
        """Return the thruster command for `now`, or None when nothing is to be commanded."""
        if self._pending is not None and now >= self._pending.start_s:
            if self._active is not None:
                self._active.close()
            self._active, self._pending = self._pending, None
            self._replans += 1
            self._outbox.append(PlanAdopted(self._active))
        command = self._command(now)
        self._last_command = command
        return command

    def _command(self, now: float) -> np.ndarray | None:
        if self.mode == Mode.IDLE:
            return None
        command = np.zeros(self._n)
        odometry = self._odometry
        if self.mode == Mode.FAILED and self._fallback is not None:
            return command if odometry is None else self._fallback.command(now, odometry[1])
        if self.mode in (Mode.PLANNING, Mode.EXECUTING) and odometry is not None:
            command = hold_commands(self.vehicle, self._faults, odometry[1], self._hold_depth)
        active = self._active
        if self.mode == Mode.EXECUTING and active is not None:
            if active.plan.strategy == StrategyKind.MPC:
                # The NMPC re-solves from the odometry every resolve_period_s; it takes the
                # current as estimated now if its settings say so (mpc.py: by default it
                # keeps its plan's estimate, which is what the others' plans fly in too).
                active.set_current(self.current_estimate())
            flown = None if odometry is None else active.command(now, odometry[1], command)
            if flown is None and now - active.start_s >= active.plan.setup.horizon and \
                    not self.busy():
                self._set_mode(Mode.DONE, f'plan finished; distance to goal '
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
                self._log(LogLevel.ERROR, text)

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
    def _log(self, level: LogLevel, text: str) -> None:
        self._outbox.append(LogEvent(LogLevel(level), text))

    def _idle_reason(self) -> str:
        # Says whether a fault would start a plan at once: an operator (or a test) reads it in
        # recovery/status before injecting or trusting a fault.
        missing = [name for name, value in (('odometry', self._odometry), ('goal', self._goal))
                   if value is None]
        if missing:
            return f'all thrusters healthy; no {" or ".join(missing)} yet'
        return 'all thrusters healthy; ready (odometry and goal received)'

    def _set_mode(self, mode: Mode, reason: str, now: float) -> None:
        if mode != self.mode:
            self.mode_since_s = now
        changed = mode != self.mode or reason != self.reason
        self.mode, self.reason = mode, reason
        if mode != Mode.PLANNING and not self._replan_active:
            self._progress = {}
        if changed:
            self._log(LogLevel.ERROR if mode == Mode.FAILED else LogLevel.INFO,
                      f'status {mode}: {reason}')
            self._outbox.append(StatusChanged())

    def _fail(self, now: float, failure: str) -> None:
        """Fail with the reason; an unsteerable set also flies settings.infeasible_action."""
        if failure.startswith('infeasible'):
            self._cancel_job()
            depth = self._odometry[1][2] if self._odometry is not None else math.nan
            self._fallback = Fallback(self.vehicle, self._faults, self.settings, now,
                                      float(depth))
            failure = f'{failure}; {self._fallback.describe()}'
        self._set_mode(Mode.FAILED, failure, now)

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

    def _request(self, now: float, kind: PlanKind, start_s: float, reason: str,
                 prepare: Callable[[], tuple]) -> None:
        settings = self.settings.for_faults(self.vehicle, self._faults)
        plan = self._plan_with(settings)

        def compute(cancel: threading.Event, progress) -> RecoveryPlan:
            setup, initial = prepare()
            return plan(setup, cancel, progress, initial)

        self._requests.append(PlanRequest(
            self._job, kind, start_s, reason, self._cancel, compute,
            searched=settings.searches_policies))

    def _start_planning(self, now: float) -> None:
        """Plan from scratch for a new fault set; hold meanwhile."""
        self._cancel_job()
        self._cancel = threading.Event()
        self._fallback = None
        faults = self._faults
        infeasible = unsteerable_reason(self.vehicle, faults)
        if infeasible is not None:          # nothing to plan: say so at once
            self._fail(now, f'infeasible: {infeasible}')
            return
        if self._odometry is None or self._goal is None:
            missing = 'odometry' if self._odometry is None else 'goal'
            self._set_mode(Mode.WAITING, f'fault set {faults.signature()}: waiting for {missing}',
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

        self._set_mode(Mode.PLANNING, f'fault set {faults.signature()}', now)
        self._request(now, PlanKind.PLAN, start_s, 'new fault set', prepare)

    def _start_replan(self, now: float, reason: str,
                      kind: PlanKind = PlanKind.REPLAN) -> None:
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

        self._log(LogLevel.INFO, f'replanning ({reason}): the new plan takes over at t = '
                  f'{switch_s:.2f} s')
        self._outbox.append(StatusChanged())
        self._request(now, kind, switch_s, reason, prepare)

    def _check_replan(self, now: float, active: ActivePlan) -> None:
        """Start a replan: a refined fault, the period, the path, the plan off the goal."""
        settings = self.settings
        if not now < self._mission_end_s or now < self._replan_retry_s:
            return
        if active.plan.setup.faults != self._faults and \
                self._fault_update_checked != self._faults:
            self._fault_update_checked = self._faults
            if active.plan.strategy == StrategyKind.MPC:
                # The NMPC's model holds the faults it was built with: give it the refined
                # set at once (predicting its effect would fly the NMPC to the end, twice).
                self._start_replan(now, 'fault estimate refined', kind=PlanKind.UPDATE)
                return
            moved = self._fault_update_effect(now, active)
            threshold = settings.replan_deviation_m or settings.replan_end_error_m
            if moved > threshold:
                reason = f'fault estimate moves the end by {moved:.2f} m' \
                    if math.isfinite(moved) else \
                    'fault estimate refined (no odometry to predict its effect from)'
                self._start_replan(now, reason, kind=PlanKind.UPDATE)
                return
            self._log(LogLevel.INFO, f'fault estimate moves the end by {moved:.3f} m: no replan')
        if np.linalg.norm(np.array(active.plan.setup.target) - self._goal[:2]) > 1e-6:
            self._start_replan(now, 'new goal')
            return
        if active.plan.strategy == StrategyKind.MPC:
            # It re-solves every resolve_period_s from the odometry in the current estimate of
            # each tick (_command): a period, path or end-error replan would only restart it.
            return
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
