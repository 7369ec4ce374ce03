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
The NMPC's reduced horizontal model and its CasADi/IPOPT solver.

mpc.py's module docstring states the model and the optimal control problem; this is their
code.

ReducedModel derives the (x, y, psi, u, v, r, rotors) model of a vehicle config with known
faults; cached_solver builds the multiple-shooting NLP once per (model, settings) and keeps it;
node_weights gives a solve the cost's weights (the formulation, MpcFormulation).
"""

from enum import StrEnum
import math
import threading
from typing import TYPE_CHECKING

from auv_fault_recovery.core.control.allocation import PLANAR_AXES
from auv_fault_recovery.core.model import dynamics, FaultState, VehicleConfig
import casadi
import numpy as np

if TYPE_CHECKING:   # annotations only: mpc.py imports this module
    from auv_fault_recovery.core.control.mpc import MpcSettings


class MpcFormulation(StrEnum):
    """What the NMPC's cost scores (see the module docstring)."""

    MISSION = 'mission'         # the position at the mission end T (and the hold, if holdable)
    TRACKING = 'tracking'       # the goal over a receding window, a terminal stop (before #28)


def end_shares(settings: 'MpcSettings', t: float, mission_end_s: float | None) -> np.ndarray:
    """
    Return the shares of the nodes k = 0..intervals (at t + k * interval_s) that bracket T.

    Linear interpolation weights of T between its two nodes (one node, share 1, when T is on
    the grid, as in every solve of a flight whose T is a whole number of intervals); all zero
    when T lies beyond the window or there is no mission end. A node within 1e-9 s of T is on
    it.
    """
    s = settings
    shares = np.zeros(s.intervals + 1)
    if mission_end_s is None or float(mission_end_s) - float(t) > s.horizon_s + 1e-9:
        return shares
    where = max(float(mission_end_s) - float(t), 0.0) / s.interval_s
    k = min(int(math.floor(where + 1e-9)), s.intervals)
    share = min(max(where - k, 0.0), 1.0) if k < s.intervals else 0.0
    shares[k] = 1.0 - share
    if share > 0.0:
        shares[k + 1] = share
    return shares


def node_weights(settings: 'MpcSettings', t: float, mission_end_s: float | None,
                 holds_position: bool) -> np.ndarray:
    """
    Return the cost's parameters of a solve from controller time t (mpc.py's docstring).

    (w_p, w_r, w_v) per node k = 0..intervals (node k at t + k * interval_s), concatenated.
    The terms at T = mission_end_s (None: no mission end, the window never reaches one) are on
    the nodes that bracket T, by their end_shares: exact when T is on the grid, and for T
    between two nodes the weighted errors of both (not the error of the interpolated state,
    whose Hessian would couple every node with every other through the parameters: a dense
    KKT block, measured 3 times the CPU per IPOPT iteration).
    """
    s = settings
    nodes = s.intervals + 1
    position, yaw, velocity = (np.zeros(nodes) for _ in range(3))
    remaining = math.inf if mission_end_s is None else float(mission_end_s) - float(t)
    mission = s.formulation == MpcFormulation.MISSION
    if not mission or remaining > s.horizon_s + 1e-9:
        position[:-1] = s.position_weight
        position[-1] = s.terminal_position_weight
        if holds_position or not mission:
            yaw[:-1] = s.yaw_rate_weight
            velocity[-1] = s.terminal_velocity_weight
        return np.concatenate([position, yaw, velocity])
    remaining = max(remaining, 0.0)
    times = np.arange(nodes) * s.interval_s
    before = times <= remaining + 1e-9
    shares = end_shares(s, t, mission_end_s)
    position[before] = s.position_weight
    position += s.end_position_weight * shares
    if holds_position:
        hold = before & (times >= remaining - s.hold_window_s - 1e-9)
        position[hold] += s.hold_position_weight
        velocity[hold] = s.hold_velocity_weight
        velocity += s.end_velocity_weight * shares
        yaw[before] = s.yaw_rate_weight
    return np.concatenate([position, yaw, velocity])


class ReducedModel:
    """The horizontal model of a vehicle with known faults, as numbers and as CasADi graphs."""

    def __init__(self, vehicle: VehicleConfig, faults: FaultState, settings: 'MpcSettings'):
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
        # Thrust T |s| s with T = F (s >= 0) or R (s < 0) is, exactly, a s|s| + b s^2 with
        # a = (F + R) / 2, b = (F - R) / 2: smooth (C1) for IPOPT where a switch on the sign
        # would not be. A symmetric vehicle has b = 0, and its graph is the one before the
        # reverse limit existed.
        modelled = list(self.modelled)
        if vehicle.symmetric_thrust:
            self._allocation = planar[:, modelled] * (gain * vehicle.max_thrust)[modelled]
            self._allocation_even = None
        else:
            forward, reverse = vehicle.max_thrust, vehicle.reverse_thrust
            self._allocation = planar[:, modelled] * (gain * 0.5 * (forward + reverse))[modelled]
            self._allocation_even = planar[:, modelled] * \
                (gain * 0.5 * (forward - reverse))[modelled]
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
        if self._allocation_even is not None:
            tau = [tau[a] + sum(self._allocation_even[a, j] * rotors[j] * rotors[j]
                                for j in range(len(rotors))) for a in range(3)]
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


# Surge and sway speed bound of the NLP for a vehicle with an attitude hold, m/s. The model
# assumes it level; its verticals level it only as far as they can oppose the horizontal
# thrusters' and the flow's (Munk) moments, which grow with the speed. Unbounded, the NMPC drove a
# BlueROV2 Heavy with a vertical thruster failed at 0.8 m/s and rolled it past 90 deg in 6 of 32
# flights of the reduced matrix (doc/results.md, 21 December 2026); 0.5 m/s is the nominal
# controller's cruise (NominalGains.max_speed), which the re-allocation law flies at 12.7 deg.
LEVEL_SPEED_LIMIT_MPS = 0.5


def _build_solver(model: ReducedModel, settings: 'MpcSettings'):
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
    nodes = intervals + 1
    parameters = casadi.MX.sym('p', parameter_size(model, settings))
    z0, goal = parameters[:nz], parameters[nz:nz + 2]
    water, previous = parameters[nz + 2:nz + 4], parameters[nz + 4:nz + 4 + nc]
    # The cost's weights per node are parameters (mpc.node_weights): one solver serves every
    # solve of a window that shrinks to the mission end T, and either formulation.
    weights = parameters[nz + 4 + nc:]
    position_w, yaw_w, velocity_w = (weights[i * nodes:(i + 1) * nodes] for i in range(3))
    successors = interval.map(intervals)(states[:, :intervals], controls,
                                         casadi.repmat(water, 1, intervals))
    constraints = casadi.vertcat(states[:, 0] - z0,
                                 casadi.vec(states[:, 1:] - successors))
    s = settings
    steps = casadi.horzcat(controls[:, 0] - previous,
                           controls[:, 1:] - controls[:, :intervals - 1])
    offsets = states[:2, :] - casadi.repmat(goal, 1, nodes)
    cost = casadi.mtimes(casadi.sum1(offsets * offsets), position_w) + \
        casadi.mtimes(states[5, :] * states[5, :], yaw_w) + \
        casadi.mtimes(casadi.sum1(states[3:6, :] * states[3:6, :]), velocity_w) + \
        s.command_weight * casadi.sumsqr(controls) + \
        s.command_rate_weight * casadi.sumsqr(steps)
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
            # The node's budget, on the wall clock and on the solving thread's CPU alike
            # (IPOPT stops at whichever comes first; on a loaded machine, the wall).
            options['ipopt.max_wall_time'] = budget
            options['ipopt.max_cpu_time'] = budget
        solvers[name] = casadi.nlpsol(f'nmpc_{name}', 'ipopt', problem, options)
    speed = np.full((intervals + 1, nz), np.inf)
    if model.vehicle.attitude_hold.active:
        # Nodes 1.. (node 0 is the measured state, whatever its speed): surge and sway.
        speed[1:, 3:5] = LEVEL_SPEED_LIMIT_MPS
    lower = np.concatenate([-speed.ravel(), np.tile(model.command_min, intervals)])
    upper = np.concatenate([speed.ravel(), np.tile(model.command_max, intervals)])
    return solvers, interval, lower, upper


def parameter_size(model: ReducedModel, settings: 'MpcSettings') -> int:
    """Return the NLP's parameter count: z0, goal, current, previous command, the weights."""
    return model.state_size + 4 + model.control_size + 3 * (settings.intervals + 1)


_SOLVER_CACHE: dict = {}
_SOLVER_CACHE_LOCK = threading.Lock()


def cached_solver(model: ReducedModel, settings: 'MpcSettings'):
    """Return the solver for a (vehicle, faults, settings): building one costs about 0.5 s."""
    key = (model.vehicle, model.faults, settings)
    with _SOLVER_CACHE_LOCK:
        if key not in _SOLVER_CACHE:
            if len(_SOLVER_CACHE) >= 16:
                _SOLVER_CACHE.pop(next(iter(_SOLVER_CACHE)))
            _SOLVER_CACHE[key] = _build_solver(model, settings)
        return _SOLVER_CACHE[key]
