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
Nonlinear model predictive control on the remaining thrusters: the peer of the policy search.

Model (reduced horizontal model of the vehicle config, derived here, not hand-written):
  state z = (x, y, psi, u, v, r, s_1..s_m): NED position, heading, body surge/sway/yaw rate
  and the rotor speeds of the m modelled thrusters (the driven ones, whose commands are the
  decision variables, and the stuck ones, whose rotors follow their stuck command: a known
  force and moment). Each step of `model_dt_s` mirrors `rollout.simulate_step` on the (X, Y, N)
  rows: the exact zero-order-hold rotor lag, thrust gain_j (a_j |s_j| s_j + b_j s_j^2) through
  the (X, Y, N) rows of B (a, b the mean and half difference of the forward and reverse limits;
  gain = efficiency, negative when inverted), the semi-implicit Euler velocity step with the
  damping implicit (diagonal M of (u, v, r), C_RB(nu) nu + C_A(nu_r) nu_r, nu_r relative to a
  constant current, the current's turning in the body, M_A nu_c_dot), then the position with the
  old heading. It ASSUMES THE VEHICLE LEVEL AND AT ITS DEPTH: roll, pitch and heave are left out
  (the vertical group holds them, `rollout.hold_commands`, with an attitude hold's roll and pitch
  rows where the vehicle file has one), as is M's surge-pitch / sway-roll coupling. Measured
  (`prediction_error`, five cases from rest: surge_port dead to (3, 0) and (-2, 4) m,
  surge_starboard dead to (0, 3) m, surge_port at 50 % and stuck at 0.3 to (3, 0) m): over the
  15 s horizon the cold solution's prediction stays within 7 mm and 0.6 mrad of
  `simulate_step` on the full 6-DOF model flying its commands (test_mpc asserts 2 cm and
  0.01 rad). Without the rotor lag (`model_rotor_lag=False`) the same predictions were 8 to
  19 cm and 20 to 37 mrad off: the 0.2 s lag is short against the 0.5 s intervals, but it
  shifts every thrust change by 0.2 s, so it stays.

Optimal control problem (multiple shooting, `intervals` piecewise-constant commands over a
window of `horizon_s`, each interval integrated in `model_dt_s` steps; CasADi SX graph solved
by IPOPT), s.t. z_{k+1} = F(z_k, c_k), z_0 = measured, command limits on c, with the cost
  sum_k [w_p,k ||p_k - p_goal||^2 + w_r,k r_k^2 + w_v,k ||nu_k||^2] + q_c sum ||c_k||^2
      + q_dc sum ||c_k - c_{k-1}||^2 + q_T ||p(T) - p_goal||^2 + q_vT ||nu(T)||^2
whose node weights are NLP parameters (node_weights), so that one solver serves every solve:
  - 'mission' (the default): what the scenario matrix scores. T is the mission end (the plan's
    horizon, controller time); p(T), nu(T) are the states interpolated at T. While T lies
    beyond the window, the old goal tracking (q_p per node, q_pN at the window's end) without
    any stop term for a vehicle that cannot stop; once T is inside, the window's cost ends at
    T (the window shrinks to it): q_p on the nodes up to T and q_T on p(T). Where the
    remaining thrusters can hold position (allocation.PlanarAllocation.holds_position), the
    hold is scored too, as the matrix's held criterion does: q_h ||p_k - p_goal||^2 and
    q_hv ||nu_k||^2 on the nodes of the last `hold_window_s` before T, q_vT ||nu(T)||^2, the
    yaw-rate term q_r, and a stop at the window's end (q_vN) before T is in sight. Where they
    cannot (the sway thruster stuck: the vehicle cannot stop), the arrival at T only: no
    velocity or yaw-rate term, which would punish the circling it cannot avoid.
  - 'tracking' (the formulation before issue #28, kept as a labelled option): the goal tracked
    over a receding window whatever the mission end, q_p per node, q_r r_k^2, q_pN and the
    terminal stop q_vN (u_N^2 + v_N^2 + r_N^2) at the window's end. It ignores T, and with the
    sway thruster stuck it asks for a stop the vehicle cannot make (0 of 36 in that cell).
The heading is free (with a dead surge thruster, position and heading cannot both be held;
the vehicle turns and drives backwards when that is shorter). CasADi's C code generation did
not finish in 400 s on this machine (#16), and 'jit' needs the same compiler step: the NLP is
an MX graph mapping one interval's SX function over the horizon, evaluated by CasADi's virtual
machine. Measured on surge_port dead to (3, 0) m (20 s flights, sigma = 0.02, 2 shared and
loaded cores, CPU time of the solving thread): building the solvers takes 0.7 s, warm solves
cost 40 ms median and 105 ms p95; with `expand=True` (the whole NLP as one SX graph) warm solves
cost 28 / 70 ms but building takes 7 s, too long at a fault, so it is off by default.

Solve budget. Each solve is warm-started from the previous solution shifted by the time since
it was computed (states, commands and IPOPT's multipliers). In simulation (`deterministic`,
the default) a solve is bounded by `max_iterations` only, so its result never depends on
wall time (the wall and CPU times are reported in `last_solve` and `stats`); in the node
(`deterministic=False`, what MpcSpec.controller gives an asynchronous controller) it is also
stopped at `solve_budget_s`, on the wall clock and on the CPU alike (IPOPT's max_wall_time and
max_cpu_time). The two bounds relate through the CPU an iteration costs: a capped warm solve
costs `max_iterations` times that, 12.6 ms median on the loaded machine of doc/results.md (21
December 2026), where the node's 0.15 s buys about 12 iterations and the flights' cap of 30
is the more generous bound (the peer at its best; on a quiet core, where an iteration costs
less, the two come closer). A solve
that ends without converging within its budget keeps the shifted previous solution to fly and
says so (`last_solve.over_budget`, `stats.over_budget`), but the next solve starts from its
last iterate: the iterations carry on across solves (real-time iteration). Restarted from the
kept solution, a stuck-sway flight hit the cap in 99 of 120 solves and drifted 4.61 m off; from
the iterate it ended 0.097 m off (doc/results.md). The first (cold) solve has its own, larger
budget (`cold_max_iterations`, `cold_solve_budget_s`), and if even that fails the controller
flies its (feasible) last iterate.

How the node must call it: `command(t, state)` of a synchronous controller solves on the
calling thread (tens of milliseconds, a cold solve up to a second), which an executor thread
must not do. Construct it with `asynchronous=True`: then `command(t, state)` never solves, it
returns within microseconds the current solution's command for time t (the depth hold on the
vertical thrusters and zero horizontal thrust until the first solution exists) and, when a
re-solve is due, hands (t, state) to the controller's worker thread (`request_solve` does
that explicitly). CasADi releases the GIL while IPOPT runs (measured: a 1 ms ticker thread kept
ticking through back-to-back solves), so the executor keeps running meanwhile. A solution
computed from the state at t_s is indexed from t_s when it arrives.

Defaults: horizon 15 s, 30 intervals, a re-solve every 0.5 s and the 0.15 s solve budget are
issue #16's. `max_iterations` = 30 is 3 times the warm solves' p95 on bench_mpc's flights and
above it with the sway thruster stuck (27); `cold_max_iterations` = 300 is IPOPT's 3000 cut to
what stays within a second or two (cold solves needed 29 to 63). The weights (position 1 per
interval, terminal position 50, terminal velocity 200: stop at the goal rather than sail
through it; command 0.01 and command rate 0.1 against chattering under noise) are a first
choice, not tuned; the mission formulation's (q_T = 50 as q_pN; with a hold q_h = 5 and q_hv =
20 per node of the last 5 s, about q_T and 200 in all, and q_vT = 200 as q_vN) carry the same
totals into the window's end. The measurements behind these: doc/results.md.

The current: the NMPC takes its plan's estimate (when it took over) and keeps it; every
re-solve starts from the measured state, which corrects for what the model gets wrong.
`follow_current_estimate=True` re-solves in the estimate as it evolves: on the six mismatched
stuck-sway scenarios of seed 0 that missed five of six (4.5 to 7.0 m) where keeping it reached
all six (0.03 to 0.11 m; doc/results.md): in mismatched water the estimate takes the thrust and
damping errors for a current that moves with the NMPC's own commands.
"""

from dataclasses import dataclass, field
import math
import threading
import time

from auv_fault_recovery.core.control.allocation import PlanarAllocation
from auv_fault_recovery.core.control.feedback import FeedbackGains
from auv_fault_recovery.core.control.mpc_model import cached_solver, MpcFormulation, \
    node_weights, ReducedModel
from auv_fault_recovery.core.model import dynamics, FaultState, VehicleConfig
from auv_fault_recovery.core.model.validation import positive, whole, whole_multiple
from auv_fault_recovery.core.sim import hold_commands
import numpy as np

# IPOPT statuses that count as a usable solution.
CONVERGED = ('Solve_Succeeded', 'Solved_To_Acceptable_Level')
# IPOPT also stops when its steps become negligible against x, at a point where it cannot
# reach `tol` in floating point (seen on cold solves of 1 s intervals); such a point is used
# when its dynamics constraints hold to this (m, rad, m/s, rad/s, rotor speed).
STALLED = 'Search_Direction_Becomes_Too_Small'
FEASIBLE = 1e-6


@dataclass(frozen=True)
class MpcSettings:
    """Horizon, solve budget and weights of the NMPC (defaults: see the module docstring)."""

    horizon_s: float = 15.0                 # prediction horizon, s
    intervals: int = 30                     # shooting intervals (piecewise-constant commands)
    resolve_period_s: float = 0.5           # s between solves; a whole number of intervals
    model_dt_s: float = 0.1                 # integration step of the model, s (= the core's)
    solve_budget_s: float = 0.15            # wall time of a warm solve (deterministic=False)
    max_iterations: int = 30                # IPOPT iterations of a warm solve
    cold_solve_budget_s: float = 2.0        # wall time of the first solve (deterministic=False)
    cold_max_iterations: int = 300          # IPOPT iterations of the first solve
    deterministic: bool = True              # bound solves by iterations only (simulation)
    model_rotor_lag: bool = True            # rotor speeds as states (see the docstring)
    expand: bool = False                    # expand the NLP to SX (see the module docstring)
    position_weight: float = 1.0            # q_p, 1/m^2 per interval
    yaw_rate_weight: float = 1.0            # q_r, s^2/rad^2
    command_weight: float = 0.01            # q_c
    command_rate_weight: float = 0.1        # q_dc
    terminal_position_weight: float = 50.0  # q_pN, 1/m^2
    terminal_velocity_weight: float = 200.0  # q_vN, s^2/m^2
    tolerance: float = 1e-6                 # IPOPT's tol
    formulation: MpcFormulation = MpcFormulation.MISSION
    end_position_weight: float = 50.0       # q_T on p(T), 1/m^2 (mission)
    end_velocity_weight: float = 200.0      # q_vT on nu(T), holdable fault sets (mission)
    hold_window_s: float = 5.0              # the held criterion's last seconds before T
    hold_position_weight: float = 5.0       # q_h per node in the hold window, 1/m^2
    hold_velocity_weight: float = 20.0      # q_hv per node in the hold window, s^2/m^2
    follow_current_estimate: bool = False   # re-solve in the estimate as it evolves (below)

    def __post_init__(self) -> None:
        """Validate; raise ValueError naming the first bad field."""
        try:
            object.__setattr__(self, 'formulation', MpcFormulation(self.formulation))
        except ValueError:
            raise ValueError(f'formulation: expected one of {[str(f) for f in MpcFormulation]}, '
                             f'got {self.formulation!r}') from None
        for name in ('horizon_s', 'resolve_period_s', 'model_dt_s', 'solve_budget_s',
                     'cold_solve_budget_s', 'tolerance', 'hold_window_s'):
            object.__setattr__(self, name, positive(getattr(self, name), name))
        for name in ('intervals', 'max_iterations', 'cold_max_iterations'):
            object.__setattr__(self, name, whole(getattr(self, name), name))
        for name in ('position_weight', 'yaw_rate_weight', 'command_weight',
                     'command_rate_weight', 'terminal_position_weight',
                     'terminal_velocity_weight', 'end_position_weight', 'end_velocity_weight',
                     'hold_position_weight', 'hold_velocity_weight'):
            object.__setattr__(self, name, positive(getattr(self, name), name,
                                                    allow_zero=True))
        for name in ('deterministic', 'model_rotor_lag', 'expand', 'follow_current_estimate'):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f'{name}: expected a bool, got {getattr(self, name)!r}')
        if whole_multiple(self.interval_s, self.model_dt_s) is None:
            raise ValueError(f'horizon_s / intervals = {self.interval_s} s must be a whole '
                             f'number of model_dt_s = {self.model_dt_s} s steps')
        shift = whole_multiple(self.resolve_period_s, self.interval_s)
        if shift is None or shift >= self.intervals:
            raise ValueError(f'resolve_period_s = {self.resolve_period_s} s must be a whole '
                             f'number of intervals ({self.interval_s} s) shorter than the '
                             f'horizon')
        if self.position_weight + self.terminal_position_weight <= 0.0:
            raise ValueError('position_weight and terminal_position_weight: at least one must '
                             'be > 0, or the goal does not enter the cost')
        if self.formulation == MpcFormulation.MISSION and self.end_position_weight <= 0.0:
            raise ValueError('end_position_weight: must be > 0 in the mission formulation, or '
                             'the position at T does not enter the cost')

    @property
    def interval_s(self) -> float:
        """Return the length of one shooting interval, s."""
        return self.horizon_s / self.intervals

    @property
    def steps_per_interval(self) -> int:
        """Return the model steps per shooting interval."""
        return whole_multiple(self.interval_s, self.model_dt_s)

    @property
    def resolve_intervals(self) -> int:
        """Return the intervals between two solves."""
        return whole_multiple(self.resolve_period_s, self.interval_s)


@dataclass(frozen=True)
class SolveReport:
    """One solve: when, how long, how many iterations, and whether its result was used."""

    t: float                  # controller time of the state it solved from, s
    wall_s: float             # wall time of the solve, s
    cpu_s: float              # CPU time of the solving thread, s
    iterations: int
    status: str               # IPOPT's return status
    converged: bool
    over_budget: bool         # not converged within its budget: the shifted previous kept
    cold: bool                # the first solve (no previous solution to start from)
    cost: float
    violation: float = math.nan   # largest dynamics residual of the iterate returned


@dataclass
class MpcStats:
    """Running statistics of one controller's solves."""

    solve_wall_s: list = field(default_factory=list)
    solve_cpu_s: list = field(default_factory=list)
    iterations: list = field(default_factory=list)
    statuses: dict = field(default_factory=dict)
    solves: int = 0
    over_budget: int = 0
    not_converged: int = 0

    def add(self, report: SolveReport) -> None:
        """Record one solve."""
        self.solves += 1
        self.solve_wall_s.append(report.wall_s)
        self.solve_cpu_s.append(report.cpu_s)
        self.iterations.append(report.iterations)
        self.statuses[report.status] = self.statuses.get(report.status, 0) + 1
        self.over_budget += int(report.over_budget)
        self.not_converged += int(not report.converged)


@dataclass(frozen=True)
class MpcSolution:
    """A solved plan: the states at the interval starts and the commands of each interval."""

    t: float                  # controller time at which states[0] holds, s
    states: np.ndarray        # (intervals + 1, reduced state size)
    controls: np.ndarray      # (intervals, driven)
    multipliers: tuple        # (lam_x, lam_g) for the next warm start
    cost: float


def _shift(array: np.ndarray, count: int) -> np.ndarray:
    """Return array shifted `count` rows earlier, its last row repeated."""
    if count <= 0:
        return array.copy()
    count = min(count, len(array) - 1)
    return np.concatenate([array[count:], np.repeat(array[-1:], count, axis=0)])


class NmpcController:
    """
    NMPC on the driven horizontal thrusters, depth hold on the vertical ones, 0 on the rest.

    t is the time since the controller took over, s; `command` re-solves every
    `resolve_period_s` of t and in between flies the current solution's command for t.
    current_ned: constant current (north, east[, down]) in m/s the model assumes (a
    disturbance estimate); `set_current` changes it for the next solve (the executive gives it
    its current estimate as it evolves).
    mission_end_s: T, the controller time the mission ends and is scored at (the plan's
    horizon); None: none (the mission formulation then tracks the goal with its window).
    asynchronous: solve in a worker thread (for the node; see the module docstring).
    """

    def __init__(self, vehicle: VehicleConfig, faults: FaultState, goal_xyz, z_ref: float,
                 settings: MpcSettings | None = None, current_ned=None,
                 asynchronous: bool = False, mission_end_s: float | None = None) -> None:
        self.settings = MpcSettings() if settings is None else settings
        if not isinstance(self.settings, MpcSettings):
            raise ValueError(f'settings: expected MpcSettings, got '
                             f'{type(self.settings).__name__}')
        goal = np.asarray(goal_xyz, dtype=float)
        if goal.shape != (3,) or not np.all(np.isfinite(goal)):
            raise ValueError(f'goal_xyz: expected 3 finite numbers (x, y, z NED), got '
                             f'{goal_xyz!r}')
        if not math.isfinite(float(z_ref)):
            raise ValueError(f'z_ref: must be finite, got {z_ref!r}')
        if mission_end_s is not None and not (math.isfinite(float(mission_end_s)) and
                                              float(mission_end_s) > 0.0):
            raise ValueError(f'mission_end_s: must be None or finite and > 0, got '
                             f'{mission_end_s!r}')
        self.mission_end_s = None if mission_end_s is None else float(mission_end_s)
        self.vehicle = vehicle
        self.faults = faults
        self.goal = goal
        self.z_ref = float(z_ref)
        self.model = ReducedModel(vehicle, faults, self.settings)
        self._solvers, self._interval, self._lower, self._upper = \
            cached_solver(self.model, self.settings)
        # Whether the hold enters the cost (mission formulation): the executive's own test.
        self.holds_position = PlanarAllocation(vehicle, faults,
                                               FeedbackGains().rcond).holds_position
        self._lock = threading.Lock()
        self._current = np.zeros(2)
        self.set_current(current_ned)
        self.asynchronous = bool(asynchronous)
        self._wake = threading.Condition(self._lock)
        self._request: tuple | None = None
        self._busy = False
        self._closed = False
        self._worker: threading.Thread | None = None
        self.reset()

    # -- state -------------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget the solution, the statistics and the schedule (a new take-over)."""
        with self._lock:
            self.solution: MpcSolution | None = None
            self._latest: MpcSolution | None = None
            self.last_solve: SolveReport | None = None
            self.stats = MpcStats()
            self._next_solve_t = -math.inf
            self._previous_command = np.zeros(self.model.control_size)
            self._request = None
            self._generation = getattr(self, '_generation', 0) + 1

    def set_current(self, current_ned) -> None:
        """Set the constant current (north, east[, down]) m/s the model assumes; None = 0."""
        if current_ned is None:
            current = np.zeros(2)
        else:
            current = np.asarray(current_ned, dtype=float).ravel()
            if current.shape not in ((2,), (3,)) or not np.all(np.isfinite(current)):
                raise ValueError(f'current_ned: expected 2 or 3 finite numbers (m/s, NED), '
                                 f'got {current_ned!r}')
            current = current[:2].copy()
        with self._lock:
            self._current = current

    @property
    def current_ned(self) -> np.ndarray:
        """Return the (north, east) current the model assumes, m/s."""
        return self._current.copy()

    # -- solving -----------------------------------------------------------------------------

    def _initial_guess(self, t: float, z0: np.ndarray):
        """
        Return (z0, x0, lam_x, lam_g, cold): the shifted latest iterate or a rough drive.

        The heading of z0 is unwrapped next to the shifted solution's (the model's heading is
        continuous, the measured one jumps at +-pi; the cost does not depend on it).
        """
        s = self.settings
        if self.solution is None:
            states, controls = self.model.guess(z0, self.goal[:2], self._current, s.intervals,
                                                s.steps_per_interval)
            return z0, np.concatenate([states.ravel(), controls.ravel()]), None, None, True
        source = self.solution if self._latest is None else self._latest
        shift = int(math.floor((t - source.t) / s.interval_s + 1e-9))
        states = _shift(source.states, shift)
        z0 = np.array(z0)
        z0[2] = states[0, 2] + (z0[2] - states[0, 2] + math.pi) % (2.0 * math.pi) - math.pi
        states[0] = z0
        controls = _shift(source.controls, shift)
        guess = np.concatenate([states.ravel(), controls.ravel()])
        lam_x, lam_g = source.multipliers
        return z0, guess, lam_x, lam_g, False

    def solve(self, t: float, state: np.ndarray) -> SolveReport:
        """Solve from the full state at controller time t (on this thread); return the report."""
        z0 = self._check_state(state)
        with self._lock:
            z0, guess, lam_x, lam_g, cold = self._initial_guess(float(t), z0)
            previous = self._previous_command.copy()
            current = self._current.copy()
            generation = self._generation
        report, solution = self._run_solver(float(t), z0, guess, lam_x, lam_g, cold,
                                            previous, current)
        with self._lock:
            if generation == self._generation:
                self._accept(report, solution)
        return report

    def _run_solver(self, t, z0, guess, lam_x, lam_g, cold, previous, current):
        s = self.settings
        nz, nc = self.model.state_size, self.model.control_size
        # Layout of the NLP variables: casadi.vec stacks the columns, one state per interval.
        weights = node_weights(s, t, self.mission_end_s, self.holds_position)
        parameters = np.concatenate([z0, self.goal[:2], current, previous, weights])
        arguments = {'x0': guess, 'p': parameters, 'lbx': self._lower, 'ubx': self._upper,
                     'lbg': 0.0, 'ubg': 0.0}
        solver = self._solvers['cold' if cold else 'warm']
        if lam_x is not None:
            arguments.update(lam_x0=lam_x, lam_g0=lam_g)
        started_wall, started_cpu = time.perf_counter(), time.thread_time()
        result = solver(**arguments)
        wall, cpu = time.perf_counter() - started_wall, time.thread_time() - started_cpu
        stats = solver.stats()
        status = str(stats.get('return_status', 'unknown'))
        violation = float(np.max(np.abs(np.asarray(result['g'])))) if result['g'].numel() \
            else 0.0
        converged = bool(stats.get('success', False)) or status in CONVERGED or \
            (status == STALLED and violation <= FEASIBLE)
        budget = s.cold_solve_budget_s if cold else s.solve_budget_s
        late = (not s.deterministic) and wall > budget
        over_budget = (not converged) or late
        values = np.asarray(result['x']).ravel()
        split = nz * (s.intervals + 1)
        solution = MpcSolution(
            t=t, states=values[:split].reshape(s.intervals + 1, nz),
            controls=np.clip(values[split:].reshape(s.intervals, nc), self.model.command_min,
                             self.model.command_max),
            multipliers=(np.asarray(result['lam_x']).ravel(),
                         np.asarray(result['lam_g']).ravel()),
            cost=float(result['f']))
        report = SolveReport(t=t, wall_s=wall, cpu_s=cpu,
                             iterations=int(stats.get('iter_count', -1)), status=status,
                             converged=converged, over_budget=over_budget, cold=cold,
                             cost=float(result['f']), violation=violation)
        return report, solution

    def _accept(self, report: SolveReport, solution: MpcSolution) -> None:
        """Take a solution, or keep the shifted previous one when the solve was over budget."""
        self.last_solve = report
        self.stats.add(report)
        # The next solve starts from this iterate, converged or not: the iterations go on
        # across solves instead of restarting from a kept solution that ages (module
        # docstring, "Solve budget").
        self._latest = solution
        if not report.over_budget or self.solution is None:
            # The first solve has nothing to fall back on: fly its last iterate (the commands
            # are within their limits whatever IPOPT's state).
            self.solution = solution

    def _check_state(self, state: np.ndarray) -> np.ndarray:
        state = np.asarray(state, dtype=float)
        size = dynamics.state_size(self.vehicle.thruster_count)
        if state.shape != (size,) or not np.all(np.isfinite(state)):
            raise ValueError(f'state: expected {size} finite numbers, got shape {state.shape}')
        return self.model.reduce(state)

    # -- commands ----------------------------------------------------------------------------

    def _driven_command(self, t: float) -> np.ndarray | None:
        if self.solution is None:
            return None
        index = int(math.floor((t - self.solution.t) / self.settings.interval_s + 1e-9))
        if index >= self.settings.intervals:
            # Every solve since has failed and the kept plan has run out: coast rather than
            # push on with its last command.
            return np.zeros(self.model.control_size)
        return self.solution.controls[max(index, 0)]

    def _full_command(self, t: float, state: np.ndarray) -> np.ndarray:
        command = hold_commands(self.vehicle, self.faults, state, self.z_ref)
        with self._lock:
            driven = self._driven_command(t)
            if driven is not None:
                self._previous_command = driven.copy()
        if driven is not None:
            command[list(self.model.driven)] = driven
        return command

    def command(self, t: float, state: np.ndarray) -> np.ndarray:
        """
        Return the full n-thruster command at controller time t for the measured state.

        Synchronous: solves first when a re-solve is due. Asynchronous: hands the solve to the
        worker when due and returns at once (zero horizontal thrust until the first solution).
        """
        t = float(t)
        state = np.asarray(state, dtype=float)
        if t >= self._next_solve_t - 1e-9:
            if self.asynchronous:
                self.request_solve(t, state)
            else:
                self._check_state(state)
                self._next_solve_t = self._schedule_after(t)
                self.solve(t, state)
        return self._full_command(t, state)

    def _schedule_after(self, t: float) -> float:
        period = self.settings.resolve_period_s
        if not math.isfinite(self._next_solve_t):
            return t + period
        # Keep the grid of solve times, skipping the ones already past.
        return self._next_solve_t + period * (math.floor((t - self._next_solve_t) / period +
                                                         1e-9) + 1)

    def request_solve(self, t: float, state: np.ndarray) -> bool:
        """
        Ask the worker thread to solve from (t, state); return at once.

        Returns False when a solve is still running (the request replaces any waiting one and
        runs when that solve ends). Only for asynchronous controllers.
        """
        if not self.asynchronous:
            raise ValueError('request_solve needs an asynchronous controller')
        self._check_state(state)
        with self._wake:
            if self._closed:
                raise ValueError('controller is closed')
            self._next_solve_t = self._schedule_after(float(t))
            self._request = (float(t), np.array(state, dtype=float), self._generation)
            if self._worker is None:
                self._worker = threading.Thread(target=self._work, name='nmpc_solver',
                                                daemon=True)
                self._worker.start()
            started = not self._busy
            self._wake.notify_all()
            return started

    def _work(self) -> None:
        while True:
            with self._wake:
                while self._request is None and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                t, state, generation = self._request
                self._request = None
                self._busy = True
                if generation != self._generation:
                    self._busy = False
                    continue
                z0 = self.model.reduce(state)
                z0, guess, lam_x, lam_g, cold = self._initial_guess(t, z0)
                previous = self._previous_command.copy()
                current = self._current.copy()
            try:
                report, solution = self._run_solver(t, z0, guess, lam_x, lam_g, cold,
                                                    previous, current)
            finally:
                with self._wake:
                    self._busy = False
            with self._wake:
                if generation == self._generation:
                    self._accept(report, solution)
                self._wake.notify_all()

    def wait_for_solve(self, count: int, timeout: float) -> bool:
        """Wait until `count` solves have finished (asynchronous); return False on timeout."""
        deadline = time.monotonic() + timeout
        with self._wake:
            while self.stats.solves < count:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return False
                self._wake.wait(remaining)
            return True

    @property
    def solving(self) -> bool:
        """Return True while the worker is solving or has a request waiting."""
        with self._lock:
            return self._busy or self._request is not None

    def close(self) -> None:
        """Stop the worker thread (asynchronous); a running solve finishes first."""
        with self._wake:
            self._closed = True
            self._wake.notify_all()
        if self._worker is not None:
            self._worker.join()

    # -- predictions -------------------------------------------------------------------------

    def predicted_states(self) -> np.ndarray | None:
        """Return the reduced states (x, y, psi, u, v, r, ...) of the current solution."""
        return None if self.solution is None else self.solution.states.copy()

    def predicted_commands(self, t: float, dt: float, duration_s: float) -> np.ndarray:
        """Return the full commands of the current solution from t, every dt, no depth hold."""
        steps = int(round(duration_s / dt))
        commands = np.zeros((steps, self.vehicle.thruster_count))
        for k in range(steps):
            driven = self._driven_command(t + k * dt)
            if driven is not None:
                commands[k, list(self.model.driven)] = driven
        return commands
