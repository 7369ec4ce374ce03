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
The plans the executive flies and the computations it requests, as plain values.

ActivePlan: a plan with the node-clock time it takes over, and the command it gives at any time
(open loop: the plan's step; feedback: its law from the odometry). PlanRequest: a recovery
computation from immutable snapshots, run in a worker thread (the node) or in line (a flight,
a test). The predictions the executive decides replans by (predict_flight, predict_hold).
"""

from dataclasses import dataclass, field
from enum import StrEnum
import math
import threading
from typing import Any, Callable, TYPE_CHECKING

from auv_fault_recovery.core.control import Law, StrategyKind
from auv_fault_recovery.core.model import FaultState, VehicleConfig
from auv_fault_recovery.core.planning import predict_under_plan, RecoveryInfeasible, \
    RecoveryPlan, SearchProgress
from auv_fault_recovery.core.sim import hold_commands, RolloutSetup, simulate_step
import numpy as np

if TYPE_CHECKING:   # annotations only: the executive imports this module
    from auv_fault_recovery.core.recovery.executive import RecoveryExecutive


class PlanKind(StrEnum):
    """How a plan came to be, and so how it takes over."""

    PLAN = 'plan'               # a new fault set: from scratch, after a hold
    REPLAN = 'replan'           # from the odometry while the running plan flies (bumpless)
    UPDATE = 'update'           # a refined fault estimate moved the running plan's end


@dataclass
class ActivePlan:
    """A plan that flies (or will) from start_s on the node clock, whatever its strategy."""

    plan: RecoveryPlan
    start_s: float
    kind: PlanKind            # how it came to be
    realtime: bool = False    # an NMPC solves in a worker thread (the node), else in line
    _law: Law | None = field(default=None, repr=False)   # the feedback law, built on first use
    _current: np.ndarray | None = field(default=None, repr=False)   # the NMPC's, set_current

    def close(self) -> None:
        """Stop what the plan's law runs in the background (an NMPC's solver thread)."""
        if self._law is not None and hasattr(self._law, 'close'):
            self._law.close()

    @property
    def law(self) -> Law | None:
        """Return what flies the plan (a feedback law, an NMPC) once its first command built it."""
        return self._law

    def set_current(self, current_ned) -> None:
        """
        Give the plan's law the current estimate as it evolves, if it takes it.

        An NMPC re-solves in it only with settings.follow_current_estimate (mpc.py's
        docstring says why it keeps its plan's estimate by default).
        """
        if self.plan.strategy == StrategyKind.MPC and \
                self.plan.feedback.settings.follow_current_estimate:
            self._current = np.array(current_ned, dtype=float)
            if self._law is not None:
                self._law.set_current(self._current)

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
        if self.plan.strategy != StrategyKind.OPEN_LOOP:
            if self._law is None:
                options = {'asynchronous': True} if self.realtime and \
                    self.plan.strategy == StrategyKind.MPC else {}
                self._law = self.plan.feedback.controller(setup.vehicle, setup.faults,
                                                          **options)
                if self._current is not None:
                    self._law.set_current(self._current)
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
    if plan.strategy == StrategyKind.OPEN_LOOP:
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
    kind: PlanKind
    start_s: float            # node clock time the plan takes over
    reason: str
    cancel: threading.Event
    compute: Callable[[threading.Event, Any], RecoveryPlan] = field(repr=False)
    searched: bool = True     # False: a token search (executive_settings.SEARCH_FREE_STRATEGIES)

    def run(self, progress: Callable[[SearchProgress], None] | None = None) -> RecoveryPlan:
        """Compute the plan (seconds of CPU); raises what the planner raises."""
        return self.compute(self.cancel, progress)


def same_failed_thrusters(old: FaultState, new: FaultState) -> bool:
    """Return True when the same thrusters are faulty in both (kinds or values may differ)."""
    return (old.thruster_count == new.thruster_count and not old.is_healthy and
            all((old.kind(i) == 'healthy') == (new.kind(i) == 'healthy')
                for i in range(old.thruster_count)))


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


def run_request(executive: 'RecoveryExecutive', request: PlanRequest, now: float,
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
