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
  rows: the exact zero-order-hold rotor lag, thrust gain_j max_j |s_j| s_j through the (X, Y, N)
  rows of B (gain = efficiency, negative when inverted), the semi-implicit Euler velocity step
  with the damping implicit (diagonal M of (u, v, r), C_RB(nu) nu + C_A(nu_r) nu_r with nu_r the
  velocity relative to a constant current, and the current's turning in the body, M_A nu_c_dot),
  then the position with the old heading. Left out:
  roll, pitch and heave (held level and at depth by the metacentric height and by the depth
  hold of `rollout.hold_commands`, which `command` flies on the vertical thrusters), and M's
  surge-pitch / sway-roll coupling (m z_g = 4.9 kg m against 147 kg). Measured
  (`prediction_error`, five cases from rest: surge_port dead to (3, 0) and (-2, 4) m,
  surge_starboard dead to (0, 3) m, surge_port at 50 % and stuck at 0.3 to (3, 0) m): over the
  15 s horizon the cold solution's prediction stays within 7 mm and 0.6 mrad of
  `simulate_step` on the full 6-DOF model flying its commands (test_mpc asserts 2 cm and
  0.01 rad). Without the rotor lag (`model_rotor_lag=False`) the same predictions were 8 to
  19 cm and 20 to 37 mrad off: the 0.2 s lag is short against the 0.5 s intervals, but it
  shifts every thrust change by 0.2 s, so it stays.

Optimal control problem (multiple shooting, `intervals` piecewise-constant commands over
`horizon_s`, each interval integrated in `model_dt_s` steps; CasADi SX graph solved by IPOPT):
  min sum_k [q_p ||p_k - p_goal||^2 + q_r r_k^2 + q_c ||c_k||^2 + q_dc ||c_k - c_{k-1}||^2]
      + q_pN ||p_N - p_goal||^2 + q_vN (u_N^2 + v_N^2 + r_N^2)
  s.t. z_{k+1} = F(z_k, c_k), z_0 = measured, command limits on c.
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
wall time (the wall time is reported in `last_solve` and `stats`); in the node
(`deterministic=False`) it is also stopped at `solve_budget_s` of wall time. A solve that ends
without converging within its budget keeps the shifted previous solution and says so
(`last_solve.over_budget`, `stats.over_budget`); the first (cold) solve has its own, larger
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

Defaults: horizon 15 s, 30 intervals, re-solve every 0.5 s and the solve budget of 0.15 s are
the issue's (its throwaway MPC's, which reached every goal of its five scenarios). Measured with
these settings in bench/bench_mpc.py (its six rows, 2 runs of 60 s each at sigma = 0.02:
1,428 warm solves): the warm solves needed 3 IPOPT iterations median, 9 at the 95th percentile
and 30 at most (one solve, not converged): `max_iterations` = 30 is 3 times the p95; CPU time
per warm solve 40 ms median, 96 ms p95 (wall time on the loaded machine 0.33 s / 0.95 s).
The cold solve needed 29 to 63 iterations, 0.2 to 0.7 s of CPU (`cold_max_iterations` = 300 is
IPOPT's own default of 3000 cut to what stays within a second or two). The weights (position
1 per interval, terminal position 50, terminal velocity 200: stop at the goal rather than sail
through it; command 0.01 and command rate 0.1 against chattering under noise) were a first
choice, not tuned: with them the four
scenarios ended 0.2 to 0.5 mm from the goal and reached 0.2 m in 5.5 to 17.5 s, the issue's
figures.
"""

from dataclasses import dataclass, field
import math
import threading
import time

from auv_fault_recovery.core import dynamics
from auv_fault_recovery.core.faults import FaultState
from auv_fault_recovery.core.rollout import hold_commands, simulate_step
from auv_fault_recovery.core.vehicle import VehicleConfig
import casadi
import numpy as np

# (X, Y, N) rows of B and of nu: surge, sway, yaw.
PLANAR_AXES = (0, 1, 5)
# IPOPT statuses that count as a usable solution.
CONVERGED = ('Solve_Succeeded', 'Solved_To_Acceptable_Level')
# IPOPT also stops when its steps become negligible against x, at a point where it cannot
# reach `tol` in floating point (seen on cold solves of 1 s intervals); such a point is used
# when its dynamics constraints hold to this (m, rad, m/s, rad/s, rotor speed).
STALLED = 'Search_Direction_Becomes_Too_Small'
FEASIBLE = 1e-6


def _positive(value, name: str, allow_zero: bool = False) -> float:
    if isinstance(value, bool):
        raise ValueError(f'{name}: expected a number, got {value!r}')
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name}: expected a number, got {value!r}') from None
    if not math.isfinite(number) or number < 0.0 or (number == 0.0 and not allow_zero):
        bound = '>= 0' if allow_zero else '> 0'
        raise ValueError(f'{name}: must be finite and {bound}, got {value!r}')
    return number


def _whole(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f'{name}: expected an integer >= 1, got {value!r}')
    return int(value)


def _multiple(numerator: float, denominator: float) -> int | None:
    ratio = numerator / denominator
    count = round(ratio)
    return count if count >= 1 and abs(ratio - count) <= 1e-9 * max(1.0, ratio) else None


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

    def __post_init__(self) -> None:
        """Validate; raise ValueError naming the first bad field."""
        for name in ('horizon_s', 'resolve_period_s', 'model_dt_s', 'solve_budget_s',
                     'cold_solve_budget_s', 'tolerance'):
            object.__setattr__(self, name, _positive(getattr(self, name), name))
        for name in ('intervals', 'max_iterations', 'cold_max_iterations'):
            object.__setattr__(self, name, _whole(getattr(self, name), name))
        for name in ('position_weight', 'yaw_rate_weight', 'command_weight',
                     'command_rate_weight', 'terminal_position_weight',
                     'terminal_velocity_weight'):
            object.__setattr__(self, name, _positive(getattr(self, name), name,
                                                     allow_zero=True))
        for name in ('deterministic', 'model_rotor_lag', 'expand'):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f'{name}: expected a bool, got {getattr(self, name)!r}')
        if _multiple(self.interval_s, self.model_dt_s) is None:
            raise ValueError(f'horizon_s / intervals = {self.interval_s} s must be a whole '
                             f'number of model_dt_s = {self.model_dt_s} s steps')
        shift = _multiple(self.resolve_period_s, self.interval_s)
        if shift is None or shift >= self.intervals:
            raise ValueError(f'resolve_period_s = {self.resolve_period_s} s must be a whole '
                             f'number of intervals ({self.interval_s} s) shorter than the '
                             f'horizon')
        if self.position_weight + self.terminal_position_weight <= 0.0:
            raise ValueError('position_weight and terminal_position_weight: at least one must '
                             'be > 0, or the goal does not enter the cost')

    @property
    def interval_s(self) -> float:
        """Return the length of one shooting interval, s."""
        return self.horizon_s / self.intervals

    @property
    def steps_per_interval(self) -> int:
        """Return the model steps per shooting interval."""
        return _multiple(self.interval_s, self.model_dt_s)

    @property
    def resolve_intervals(self) -> int:
        """Return the intervals between two solves."""
        return _multiple(self.resolve_period_s, self.interval_s)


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


class ReducedModel:
    """The horizontal model of a vehicle with known faults, as numbers and as CasADi graphs."""

    def __init__(self, vehicle: VehicleConfig, faults: FaultState, settings: MpcSettings):
        n = vehicle.thruster_count
        if faults.thruster_count != n:
            raise ValueError(f'fault state has {faults.thruster_count} thrusters, vehicle {n}')
        controllable = faults.controllable()
        gain = faults.thrust_gain()
        planar = np.asarray(vehicle.thruster_allocation)[list(PLANAR_AXES)]
        self.driven = tuple(i for i in vehicle.indices_in_group('horizontal')
                            if controllable[i])
        if not self.driven:
            raise ValueError('no controllable horizontal thruster left: nothing to drive')
        # A stuck rotor pushes whatever is asked: a known force and moment.
        self.stuck = tuple(i for i in range(n) if faults.stuck_mask()[i] and gain[i] != 0.0 and
                           np.linalg.norm(planar[:, i]) > 1e-12)
        self.stuck_commands = np.clip(np.nan_to_num(faults.stuck_values())[list(self.stuck)],
                                      vehicle.command_min[list(self.stuck)],
                                      vehicle.command_max[list(self.stuck)])
        self.modelled = self.driven + self.stuck
        self.vehicle = vehicle
        self.faults = faults
        self.settings = settings
        self.lag = settings.model_rotor_lag
        self.rotor_count = len(self.modelled) if self.lag else 0
        self.state_size = 6 + self.rotor_count
        self.control_size = len(self.driven)
        self.command_min = np.array(vehicle.command_min)[list(self.driven)]
        self.command_max = np.array(vehicle.command_max)[list(self.driven)]
        self._allocation = planar[:, list(self.modelled)] * \
            (gain * vehicle.max_thrust)[list(self.modelled)]
        mass = np.asarray(vehicle.mass_matrix)
        rigid = np.asarray(vehicle.rigid_body_mass_matrix)
        added = np.asarray(vehicle.added_mass_matrix)
        axes = list(PLANAR_AXES)
        self._mass = np.diag(mass)[axes]
        self._rigid = np.diag(rigid)[axes]
        self._added = np.diag(added)[axes]
        self._linear = np.asarray(vehicle.linear_damping)[axes]
        self._quadratic = np.asarray(vehicle.quadratic_damping)[axes]
        self._lag_gain = dynamics.rotor_lag_gain(settings.model_dt_s,
                                                 vehicle.thruster_time_constant)

    def reduce(self, state: np.ndarray) -> np.ndarray:
        """Return the reduced state z of a full state vector."""
        state = np.asarray(state, dtype=float)
        yaw = float(dynamics.quaternion_to_euler(state[dynamics.STATE_QUATERNION])[2])
        nu = state[dynamics.STATE_VELOCITY][list(PLANAR_AXES)]
        rotors = state[dynamics.STATE_ROTOR_OFFSET:][list(self.modelled)] if self.lag else []
        return np.concatenate([state[:2], [yaw], nu, rotors])

    def step(self, z, c, current_ned, cos=casadi.cos, sin=casadi.sin, fabs=casadi.fabs,
             vertcat=casadi.vertcat):
        """Return z after one model step under driven commands c (CasADi or numpy)."""
        x, y, psi, u, v, r = (z[i] for i in range(6))
        inputs = [c[i] for i in range(self.control_size)] + list(self.stuck_commands)
        if self.lag:
            rotors = [z[6 + i] + self._lag_gain * (inputs[i] - z[6 + i])
                      for i in range(self.rotor_count)]
        else:
            rotors = inputs
        thrust = [fabs(s) * s for s in rotors]
        tau = [sum(self._allocation[a, j] * thrust[j] for j in range(len(thrust)))
               for a in range(3)]
        u_c = cos(psi) * current_ned[0] + sin(psi) * current_ned[1]
        v_c = -sin(psi) * current_ned[0] + cos(psi) * current_ned[1]
        u_r, v_r = u - u_c, v - v_c
        rb, ad = self._rigid, self._added
        # C_RB(nu) nu + C_A(nu_r) nu_r - M_A nu_c_dot for diagonal 3-DOF mass matrices
        # (Fossen 2011, 6.43; nu_c_dot = -omega x nu_c = (r v_c, -r u_c, 0) as in
        # dynamics.current_acceleration).
        explicit = (-rb[1] * v * r - ad[1] * v_r * r - ad[0] * r * v_c,
                    rb[0] * u * r + ad[0] * u_r * r + ad[1] * r * u_c,
                    (rb[1] - rb[0]) * u * v + (ad[1] - ad[0]) * u_r * v_r)
        relative = (u_r, v_r, r)
        current = (u_c, v_c, 0.0)
        dt = self.settings.model_dt_s
        nu_next = []
        for a, nu_a in enumerate((u, v, r)):
            damping = self._linear[a] + self._quadratic[a] * fabs(relative[a])
            nu_next.append((self._mass[a] * nu_a + dt * (tau[a] - explicit[a] +
                                                         damping * current[a])) /
                           (self._mass[a] + dt * damping))
        u1, v1, r1 = nu_next
        return vertcat(x + dt * (cos(psi) * u1 - sin(psi) * v1),
                       y + dt * (sin(psi) * u1 + cos(psi) * v1),
                       psi + dt * r1, u1, v1, r1, *(rotors if self.lag else []))

    def guess(self, z0: np.ndarray, goal: np.ndarray, current_ned, intervals: int,
              steps_per_interval: int, gain: float = 0.5) -> tuple:
        """
        Return (states, controls) of a rough drive to the goal: the cold start of the NLP.

        A PD law on the position error in the body frame, allocated over the driven thrusters
        on the (X, Y) rows only (the heading is left free), flown on this model. Starting the
        NLP at rest with zero commands would start it at a stationary point: the thrust
        |s| s has zero slope at s = 0.
        """
        planar = self._allocation[:2, :self.control_size]
        pinv = np.linalg.pinv(planar)
        z = np.array(z0, dtype=float)
        states, controls = [z.copy()], []
        for _ in range(intervals):
            cos, sin = math.cos(z[2]), math.sin(z[2])
            error = np.array(goal, dtype=float) - z[:2]
            error_body = np.array([cos * error[0] + sin * error[1],
                                   -sin * error[0] + cos * error[1]])
            wanted = 60.0 * (gain * error_body - z[3:5])
            thrust = pinv @ wanted
            command = np.sign(thrust) * np.sqrt(np.abs(thrust))
            command = np.clip(command, self.command_min, self.command_max)
            for _ in range(steps_per_interval):
                z = self.step_numpy(z, command, current_ned)
            states.append(z.copy())
            controls.append(command)
        return np.array(states), np.array(controls)

    def step_numpy(self, z: np.ndarray, c: np.ndarray, current_ned) -> np.ndarray:
        """Return z after one model step, in numpy (for the proxy and the tests)."""
        return self.step(z, c, current_ned, cos=np.cos, sin=np.sin, fabs=np.abs,
                         vertcat=lambda *a: np.array(a, dtype=float))


def _build_solver(model: ReducedModel, settings: MpcSettings):
    """Return the IPOPT solvers (cold, warm) and the bounds of the multiple-shooting NLP."""
    nz, nc, intervals = model.state_size, model.control_size, settings.intervals
    z = casadi.SX.sym('z', nz)
    c = casadi.SX.sym('c', nc)
    current = casadi.SX.sym('current', 2)
    z_next = z
    for _ in range(settings.steps_per_interval):
        z_next = model.step(z_next, c, current)
    # One interval as an SX function, mapped over the horizon in an MX graph: the derivatives
    # are the small interval function's, and the solvers build in 0.7 s, not 7 s as one
    # expanded SX graph (measured; see the module docstring).
    interval = casadi.Function('interval', [z, c, current], [z_next])
    states = casadi.MX.sym('Z', nz, intervals + 1)
    controls = casadi.MX.sym('C', nc, intervals)
    parameters = casadi.MX.sym('p', nz + 2 + 2 + nc)
    z0, goal = parameters[:nz], parameters[nz:nz + 2]
    water, previous = parameters[nz + 2:nz + 4], parameters[nz + 4:]
    successors = interval.map(intervals)(states[:, :intervals], controls,
                                         casadi.repmat(water, 1, intervals))
    constraints = casadi.vertcat(states[:, 0] - z0,
                                 casadi.vec(states[:, 1:] - successors))
    s = settings
    steps = casadi.horzcat(controls[:, 0] - previous,
                           controls[:, 1:] - controls[:, :intervals - 1])
    cost = s.position_weight * casadi.sumsqr(states[:2, :intervals] -
                                             casadi.repmat(goal, 1, intervals)) + \
        s.yaw_rate_weight * casadi.sumsqr(states[5, :intervals]) + \
        s.command_weight * casadi.sumsqr(controls) + \
        s.command_rate_weight * casadi.sumsqr(steps) + \
        s.terminal_position_weight * casadi.sumsqr(states[:2, intervals] - goal) + \
        s.terminal_velocity_weight * casadi.sumsqr(states[3:6, intervals])
    variables = casadi.vertcat(casadi.vec(states), casadi.vec(controls))
    problem = {'x': variables, 'p': parameters, 'f': cost, 'g': constraints}
    solvers = {}
    for name, iterations, budget in (('cold', s.cold_max_iterations, s.cold_solve_budget_s),
                                     ('warm', s.max_iterations, s.solve_budget_s)):
        options = {'print_time': False, 'ipopt.print_level': 0, 'ipopt.sb': 'yes',
                   'ipopt.tol': s.tolerance, 'ipopt.max_iter': iterations,
                   'expand': s.expand}
        if name == 'warm':
            options.update({'ipopt.warm_start_init_point': 'yes',
                            'ipopt.warm_start_bound_push': 1e-6,
                            'ipopt.warm_start_mult_bound_push': 1e-6,
                            'ipopt.mu_init': 1e-4})
        if not s.deterministic:
            options['ipopt.max_wall_time'] = budget
        solvers[name] = casadi.nlpsol(f'nmpc_{name}', 'ipopt', problem, options)
    lower = np.concatenate([np.full(nz * (intervals + 1), -np.inf),
                            np.tile(model.command_min, intervals)])
    upper = np.concatenate([np.full(nz * (intervals + 1), np.inf),
                            np.tile(model.command_max, intervals)])
    return solvers, interval, lower, upper


_SOLVER_CACHE: dict = {}
_SOLVER_CACHE_LOCK = threading.Lock()


def _cached_solver(model: ReducedModel, settings: MpcSettings):
    """Return the solver for a (vehicle, faults, settings): building one costs about 0.5 s."""
    key = (model.vehicle, model.faults, settings)
    with _SOLVER_CACHE_LOCK:
        if key not in _SOLVER_CACHE:
            if len(_SOLVER_CACHE) >= 16:
                _SOLVER_CACHE.pop(next(iter(_SOLVER_CACHE)))
            _SOLVER_CACHE[key] = _build_solver(model, settings)
        return _SOLVER_CACHE[key]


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
    disturbance estimate); `set_current` changes it for the next solve.
    asynchronous: solve in a worker thread (for the node; see the module docstring).
    """

    def __init__(self, vehicle: VehicleConfig, faults: FaultState, goal_xyz, z_ref: float,
                 settings: MpcSettings | None = None, current_ned=None,
                 asynchronous: bool = False) -> None:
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
        self.vehicle = vehicle
        self.faults = faults
        self.goal = goal
        self.z_ref = float(z_ref)
        self.model = ReducedModel(vehicle, faults, self.settings)
        self._solvers, self._interval, self._lower, self._upper = \
            _cached_solver(self.model, self.settings)
        self._current = np.zeros(2)
        self.set_current(current_ned)
        self.asynchronous = bool(asynchronous)
        self._lock = threading.Lock()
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
        self._current = current

    @property
    def current_ned(self) -> np.ndarray:
        """Return the (north, east) current the model assumes, m/s."""
        return self._current.copy()

    # -- solving -----------------------------------------------------------------------------

    def _initial_guess(self, t: float, z0: np.ndarray):
        """
        Return (z0, x0, lam_x, lam_g, cold): the shifted previous solution or a rough drive.

        The heading of z0 is unwrapped next to the shifted solution's (the model's heading is
        continuous, the measured one jumps at +-pi; the cost does not depend on it).
        """
        s = self.settings
        if self.solution is None:
            states, controls = self.model.guess(z0, self.goal[:2], self._current, s.intervals,
                                                s.steps_per_interval)
            return z0, np.concatenate([states.ravel(), controls.ravel()]), None, None, True
        shift = int(math.floor((t - self.solution.t) / s.interval_s + 1e-9))
        states = _shift(self.solution.states, shift)
        z0 = np.array(z0)
        z0[2] = states[0, 2] + (z0[2] - states[0, 2] + math.pi) % (2.0 * math.pi) - math.pi
        states[0] = z0
        controls = _shift(self.solution.controls, shift)
        guess = np.concatenate([states.ravel(), controls.ravel()])
        lam_x, lam_g = self.solution.multipliers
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
        parameters = np.concatenate([z0, self.goal[:2], current, previous])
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
                             cost=float(result['f']))
        return report, solution

    def _accept(self, report: SolveReport, solution: MpcSolution) -> None:
        """Take a solution, or keep the shifted previous one when the solve was over budget."""
        self.last_solve = report
        self.stats.add(report)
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


@dataclass(frozen=True)
class MpcFlight:
    """A closed-loop flight of the NMPC on the core model."""

    times: np.ndarray           # (K + 1,) s
    states: np.ndarray          # (K + 1, state size)
    commands: np.ndarray        # (K, n) commanded (before noise and saturation)
    final_error_m: float        # horizontal distance to the goal at the end
    time_to_tolerance_s: float  # first time within `tolerance_m` of the goal, inf if never
    cpu_s: float                # CPU time of the controller's command() calls, solves included
    stats: MpcStats

    @property
    def final_state(self) -> np.ndarray:
        """Return the state at the end of the flight."""
        return self.states[-1]


def fly_mpc(vehicle_truth: VehicleConfig, faults_true: FaultState, controller: NmpcController,
            start_state: np.ndarray, duration_s: float, dt: float = 0.1,
            noise_std: float = 0.0, seed: int = 0, current_ned=None,
            tolerance_m: float = 0.2, noise: np.ndarray | None = None) -> MpcFlight:
    """
    Fly the controller in closed loop on `simulate_step` with the truth model.

    Gaussian command noise (std noise_std, generator seeded with seed) is added before
    saturation, as in the kernel; noise: a given (K, n) noise sequence instead (e.g. one run
    of rollout.command_noise, for common random numbers with other strategies). The controller
    sees the true state and is reset first (t = 0 at the start).
    """
    if controller.asynchronous:
        raise ValueError('fly_mpc needs a synchronous controller')
    steps = _multiple(_positive(duration_s, 'duration_s'), _positive(dt, 'dt'))
    if steps is None:
        raise ValueError(f'duration_s {duration_s} must be a whole number of dt {dt} steps')
    noise_std = _positive(noise_std, 'noise_std', allow_zero=True)
    current = None if current_ned is None else np.asarray(current_ned, dtype=float)
    if current is not None and current.shape == (2,):
        current = np.append(current, 0.0)
    rng = np.random.default_rng(seed)
    controller.reset()
    state = np.array(start_state, dtype=float)
    n = vehicle_truth.thruster_count
    if noise is not None:
        noise = np.asarray(noise, dtype=float)
        if noise.shape != (steps, n) or not np.all(np.isfinite(noise)):
            raise ValueError(f'noise: expected ({steps}, {n}) finite numbers, got '
                             f'{noise.shape}')
    states, commands = [state], []
    goal = controller.goal[:2]
    reached = math.inf
    cpu = 0.0
    for k in range(steps):
        t = k * dt
        if math.isinf(reached) and np.linalg.norm(state[:2] - goal) <= tolerance_m:
            reached = t
        started = time.thread_time()
        command = controller.command(t, state)
        cpu += time.thread_time() - started
        commands.append(command)
        if noise is not None:
            noisy = command + noise[k]
        elif noise_std > 0.0:
            noisy = command + rng.normal(0.0, noise_std, n)
        else:
            noisy = command
        state = simulate_step(vehicle_truth, faults_true, state, noisy, dt, current_ned=current)
        states.append(state)
    final_error = float(np.linalg.norm(state[:2] - goal))
    if math.isinf(reached) and final_error <= tolerance_m:
        reached = steps * dt
    return MpcFlight(times=np.arange(steps + 1) * dt, states=np.array(states),
                     commands=np.array(commands), final_error_m=final_error,
                     time_to_tolerance_s=reached, cpu_s=cpu,
                     stats=controller.stats)


def prediction_error(controller: NmpcController, state: np.ndarray, dt: float = 0.1,
                     current_ned=None) -> np.ndarray:
    """
    Return the prediction error of the current solution against the core model.

    Per interval start: the horizontal distance (m) and the heading difference (rad) between
    the solution's predicted state and `simulate_step` flying its commands (with the depth
    hold) from `state`, shape (intervals + 1, 2).
    """
    solution = controller.solution
    if solution is None:
        raise ValueError('no solution: solve first')
    s = controller.settings
    steps = _multiple(s.interval_s, dt)
    if steps is None:
        raise ValueError(f'dt {dt} must divide the interval {s.interval_s} s')
    current = None if current_ned is None else np.append(np.asarray(current_ned)[:2], 0.0)
    full = np.array(state, dtype=float)
    errors = []
    for k in range(s.intervals + 1):
        z = controller.model.reduce(full)
        predicted = solution.states[k]
        heading = (z[2] - predicted[2] + math.pi) % (2 * math.pi) - math.pi
        errors.append((float(np.linalg.norm(z[:2] - predicted[:2])), abs(heading)))
        if k == s.intervals:
            break
        for _ in range(steps):
            command = hold_commands(controller.vehicle, controller.faults, full,
                                    controller.z_ref)
            command[list(controller.model.driven)] = solution.controls[k]
            full = simulate_step(controller.vehicle, controller.faults, full, command, dt,
                                 current_ned=current)
    return np.array(errors)


def reference_flight(controller: NmpcController, start_state: np.ndarray, dt: float,
                     current_ned=None) -> tuple:
    """
    Return (states (K + 1, size), commands (K, n)) of the solution flown on the core model.

    The current solution's commands (driven thrusters) over its horizon at steps of dt, with
    the depth hold on the vertical thrusters, on `simulate_step` with the controller's own
    vehicle and faults from start_state: the MPC's noiseless prediction at full order.
    """
    solution = controller.solution
    if solution is None:
        raise ValueError('no solution: solve first')
    steps = _multiple(controller.settings.horizon_s, _positive(dt, 'dt'))
    if steps is None:
        raise ValueError(f'dt {dt} must divide the horizon {controller.settings.horizon_s} s')
    current = None if current_ned is None else np.append(np.asarray(current_ned)[:2], 0.0)
    state = np.array(start_state, dtype=float)
    states, commands = [state], []
    driven = list(controller.model.driven)
    for k in range(steps):
        command = hold_commands(controller.vehicle, controller.faults, state, controller.z_ref)
        command[driven] = controller._driven_command(solution.t + k * dt)
        state = simulate_step(controller.vehicle, controller.faults, state, command, dt,
                              current_ned=current)
        states.append(state)
        commands.append(command)
    return np.array(states), np.array(commands)


def mpc_noisy_rollouts(controller: NmpcController, setup, noise: np.ndarray | None = None,
                       perturbation=None, gains=None):
    """
    Return the robustness proxy of the NMPC: S noisy runs as a rollout.RolloutResult.

    For the portfolio's robustness table (the same setup, noise and perturbation as the
    candidate policies: setup is a rollout.RolloutSetup, noise (S, K, n), perturbation an
    optional uncertainty.ModelPerturbation of S runs; gains: feedback.FeedbackGains of the
    tracking law, None = its defaults). The controller should assume setup.current.

    Why a proxy: the NMPC's own closed-loop noisy runs do not fit a recovery's budget. One
    60 s run at sigma = 0.05 is 120 solves, 8.5 s of CPU here (bench/bench_mpc.py --proxy):
    30 runs are about 250 s, against a planning deadline of 0.8 s. The proxy: one solve from
    setup.start (skipped when the controller already holds a solution for t = 0), its commands
    flown noiselessly on the core model over the MPC horizon (reference_flight), then that
    prediction tracked with its commands as feedforward by the project's tracking law
    (feedback.TrackingFeedback; its re-allocation law on the goal after the horizon), every
    run at once in the batched feedback kernel: 0.5 to 1 s of CPU, the cold solve included.
    Against the NMPC itself on the same noise (bench_mpc.py --proxy: 10 runs of 60 s at
    sigma = 0.05 from rest; surge_port dead to (3, 0) and (-2, 4) m, surge_starboard dead to
    (0, 3) m, surge_port at 50 % to (3, 0) m): final error mean 0.4 mm against 1.2 to 1.3 mm,
    p95 0.8 to 1.0 against 2.1 to 2.3 mm, C (product of diag Q) 1.6e-14 to 2.4e-14 against
    0.95e-12 to 1.26e-12 m^4: the proxy's feedback holds the goal tighter than the NMPC's
    weights do, so it flatters the spread; mean time to 2 cm 7.5 against 7.1 s, 24.7 against
    19.2 s, 18.1 against 14.3 s and 6.5 against 7.6 s: slower where the goal lies beyond the
    first 15 s horizon (the re-allocation law, not the NMPC, finishes the approach), so R =
    E[d] + E[t] is off by -1.1 to +5.5 s. Both are orders of magnitude inside the open-loop
    policies' figures (0.1 to 0.3 m, C ~ 1e-4 m^4 in the README), so the proxy ranks the NMPC
    where its own runs would against them.
    """
    from auv_fault_recovery.core import feedback
    if setup.vehicle is not controller.vehicle and setup.vehicle != controller.vehicle:
        raise ValueError('setup and controller must use the same vehicle model')
    if setup.faults != controller.faults:
        raise ValueError('setup and controller must assume the same faults')
    start = np.array(setup.start)
    if controller.solution is None or controller.solution.t != 0.0:
        controller.reset()
        controller.solve(0.0, start)
    # The reference in the planning model's water, as the runs are flown.
    states, commands = reference_flight(controller, start, setup.dt, setup.current)
    law = feedback.TrackingFeedback(controller.vehicle, controller.faults, states, commands,
                                    setup.dt, tuple(controller.goal), controller.z_ref, gains)
    return feedback.batched_feedback_rollout(setup, law, noise, perturbation=perturbation)
