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
Simulated flights of a fault scenario, through the recovery node's own executive.

One flight, on the core model, as the three nodes run it (mock_vehicle_node's loop):
  - the truth: the Girona 500 model with the scenario's model mismatch (damping and thrust
    scale factors) and constant current, Gaussian command noise before saturation, and
    odometry with the mock vehicle's sensor noise, stepped at the control rate (20 Hz: the
    mock vehicle steps at 50 Hz, but the commands change at 20 Hz and a step of 0.05 s is
    within the 1 % the semi-implicit Euler step keeps at 0.1 s, test_rollout.py; the scalar
    step is what a flight costs: 2.5 times fewer of them);
  - before the fault: from rest at (0, 0, 5) m heading north, the goal sent at t = 0; start
    'rest' breaks the thruster at once, 'cruising' after CRUISE_S of nominal control toward
    the goal (the demo's moment: moving at the goal, short of it);
  - the fault is known to the recovery `detection_latency_s` later (the fault monitor's
    measured p95 is 0.25 s, bench_fdi.py, for a dead thruster commanded at >= 0.2); until then
    the nominal controller flies on, blind to it. With detection 'monitor' the recovery is
    told instead what the fault monitor's detector (core/estimation/fault_detection.py, its
    defaults) isolates from the thruster_state the mock vehicle publishes: the noisy command after
    saturation and each rotor's true thrust with 1 N of noise (mock_vehicle_node's
    thrust_noise_std), at the control rate. Then a fault the commands do not reveal (a rotor
    stuck near what it is asked for) is found late, or first as another kind, and a
    thrust mismatch may be isolated as a partial fault, as in the demo; the flight runs
    `lead + horizon_s` from the first isolation;
  - then the method flies: the RecoveryExecutive (core/recovery/executive.py, the node's logic)
    with the method's parameters, ticked at control_rate_hz with every odometry sample as an event;
    its plan requests run in line, and their results take over at the start time the
    executive gave them, exactly as when a worker thread delivers them in time.
The search of a flight is bounded by generations (`search_generations`), not by wall time:
the node's 0.8 s deadline bought 281 generations in the default demo on this 2-core machine
(README) and 190 on a loaded one; a fixed budget makes a flight a function of its scenario
and seed only, so that a campaign gives the same table on a laptop and on a cluster.

Methods: 'none' (the nominal controller keeps commanding as if healthy), 'pinv' (the nominal
controller's pseudo-inverse allocation without the failed thrusters: the demo's old
re-allocation baseline), and the executive with one strategy forced and no replan:
'reallocation' (feedback.ReallocationFeedback), 'tracking' (the best DE plan tracked by
feedback), 'top1' (the DE policy best in the noiseless model, open loop, of the package's
refined and seeded candidates), 'paper' (the paper's pipeline: DE alone, no refinement, no
feedback seed, no warm start, the top n distinct policies, 30 noisy runs, eqs. (3)-(6), the
covariance-selected policy flown open loop, one plan; executive_settings.PAPER_PIPELINE),
'paper_refined' (the same covariance selection over the refined, seeded candidates: the
package's extension of it), 'mpc' (the NMPC peer, core/control/mpc.py, re-solving every 0.5 s
from the odometry, deterministic: iteration-bounded solves); 'recovery' (the node's defaults:
the portfolio's robustness selection, replanning); and 'first_plan' (the recovery's first
selection flown to its end, no replan).

Two criteria score a flight (FlightResult): `reached`, the distance to the goal at the mission
end T within NEAR_M, the predecessors' criterion; and `held`, what a user wants: reached, and,
where the thrusters left can hold a position (control's PlanarAllocation.holds_position, on
the scenario's true fault set), within NEAR_M over the last HOLD_WINDOW_S before T and slower
than HOLD_SPEED_MPS at T. Where they cannot (a stuck thruster no other can oppose: the sway
thruster stuck, whose sideways force nothing cancels), the vehicle cannot stop on the goal and
`held` is the arrival, `reached`; FlightResult.holds_position says which.

The CPU of a flight (`cpu_s`) is the process CPU time (every thread of it: the rollout pool
when threads > 1, the solver's) of everything the flying method computes: the commands of the
nominal controller before the fault is known, then the method's commands, the executive's
events and ticks, every plan request (search, refinement, robustness runs, portfolio) and every
NMPC solve. The truth's simulation, the odometry noise and the fault monitor's detector are
outside it. `compute_s` is the wall time of the plan requests only; `budget` says what bounds
the method's computation.
"""

from dataclasses import dataclass, field, replace
import math
import time

from auv_fault_recovery.core.control import FeedbackGains, NominalController, PlanarAllocation
from auv_fault_recovery.core.estimation import FaultDetector
from auv_fault_recovery.core.model import describe_faults, dynamics, FaultState, \
    load_default_vehicle, perturbed_vehicle, VehicleConfig
from auv_fault_recovery.core.recovery.events import Mode
from auv_fault_recovery.core.recovery.executive import RecoveryExecutive
from auv_fault_recovery.core.recovery.executive_settings import ExecutiveSettings
from auv_fault_recovery.core.recovery.plans import PlanKind, run_request
from auv_fault_recovery.core.recovery.recovery_parameters import with_overrides
from auv_fault_recovery.core.sim import CompiledStep, horizontal_rank, initial_state, \
    thruster_forces, tilt_and_depth_error
import numpy as np

FAULT_TYPES = ('dead', 'partial', 'stuck', 'inverted')
STARTS = ('rest', 'cruising')
DETECTIONS = ('latency', 'monitor')
METHODS = ('none', 'pinv', 'reallocation', 'tracking', 'top1', 'paper', 'paper_refined',
           'recovery', 'mpc', 'first_plan')
START_POSITION = (0.0, 0.0, 5.0)
CRUISE_S = 4.5             # the demo's fault time: 3 m short of a goal 5 m ahead
NEAR_M = 0.2               # the predecessors' success radius
# The stricter criterion (`held`, module docstring): the last 5 s before T within NEAR_M, and
# at T slower than 0.05 m/s, at which the vehicle needs 4 s to cross the 0.2 m radius: it is
# stopped on the goal, not passing through it at the scoring instant (the shrinking-horizon
# NMPC of issue #28 passed at 0.19 to 0.34 m/s, 0.87 to 1.33 m away 5 s before T). A vehicle
# holding by feedback in the mismatch current (0.05 m/s) stays well below it (doc/campaigns.md).
HOLD_WINDOW_S = 5.0
HOLD_SPEED_MPS = 0.05
# Odometry noise of mock_vehicle_node (its parameter defaults, config/mock_vehicle.yaml).
POSITION_NOISE_M = 0.01
ORIENTATION_NOISE_RAD = 0.002
LINEAR_VELOCITY_NOISE = 0.005
ANGULAR_VELOCITY_NOISE = 0.002
THRUST_NOISE_N = 1.0       # thrust_noise_std: the feedback the fault monitor reads
MONITOR_WARM_S = 1.0       # the monitor's watch before t = 0: > its settle_time_s, 0.6 s
NO_REPLANS = {'replan_period_s': 0.0, 'replan_deviation_m': 0.0, 'replan_end_error_m': 0.0}
METHOD_PARAMETERS = {
    'reallocation': {'strategy': 'reallocation', **NO_REPLANS},
    'tracking': {'strategy': 'tracking', **NO_REPLANS},
    'top1': {'strategy': 'top1', **NO_REPLANS},
    'paper': {'strategy': 'paper', **NO_REPLANS},
    'paper_refined': {'strategy': 'paper_refined', **NO_REPLANS},
    'recovery': {},
    'mpc': {'strategy': 'mpc', **NO_REPLANS},
    'first_plan': dict(NO_REPLANS),
}


@dataclass(frozen=True)
class FlightScenario:
    """One fault scenario: what breaks, when, where the vehicle goes, and the water."""

    fault_type: str            # 'dead' | 'partial' | 'stuck' | 'inverted'
    fault_thruster: int        # thruster index (0 surge_port, 1 surge_starboard, 4 sway)
    fault_value: float = 0.0   # efficiency (partial) or stuck command (stuck)
    start: str = 'rest'        # 'rest' | 'cruising'
    goal: tuple = (3.0, 0.0)   # (x, y) m NED; the vehicle starts at (0, 0, 5) heading north
    damping_scale: float = 1.0
    thrust_scale: float = 1.0
    current_ned: tuple = (0.0, 0.0, 0.0)
    command_noise_std: float = 0.02
    detection_latency_s: float = 0.25
    detection: str = 'latency'  # 'latency' | 'monitor' (module docstring)
    duration_s: float = 60.0   # flight after the recovery takes over, beyond its lead
    seed: int = 0
    search_generations: int = 250
    # A later failure: (thruster, kind, value, seconds after the first fault); () for none.
    second_fault: tuple = ()
    # Further faults, any number: ((thruster, kind, value, seconds after the first fault >= 0),
    # ...); 0 fails with the first, in the same step. second_fault is one of them, later.
    more_faults: tuple = ()

    def __post_init__(self) -> None:
        """Validate; raise ValueError naming the bad field."""
        if self.fault_type not in FAULT_TYPES:
            raise ValueError(f'fault_type must be one of {FAULT_TYPES}, got '
                             f'{self.fault_type!r}')
        if self.start not in STARTS:
            raise ValueError(f'start must be one of {STARTS}, got {self.start!r}')
        if self.detection not in DETECTIONS:
            raise ValueError(f'detection must be one of {DETECTIONS}, got {self.detection!r}')
        if int(self.fault_thruster) != self.fault_thruster or self.fault_thruster < 0:
            raise ValueError(f'fault_thruster must be an index >= 0, got '
                             f'{self.fault_thruster!r}')
        for name, length in (('goal', 2), ('current_ned', 3)):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (length,) or not np.all(np.isfinite(value)):
                raise ValueError(f'{name} must be {length} finite numbers')
            object.__setattr__(self, name, tuple(float(x) for x in value))
        for name in ('damping_scale', 'thrust_scale', 'duration_s'):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0.0):
                raise ValueError(f'{name} must be > 0, got {getattr(self, name)!r}')
        for name in ('command_noise_std', 'detection_latency_s'):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0.0):
                raise ValueError(f'{name} must be >= 0, got {getattr(self, name)!r}')
        if int(self.search_generations) != self.search_generations or \
                self.search_generations < 1:
            raise ValueError('search_generations must be an integer >= 1')
        FaultState.healthy(self.fault_thruster + 1).with_fault(
            self.fault_thruster, kind=self.fault_type, value=self._fault_argument())
        if self.second_fault:
            if len(self.second_fault) != 4 or not (float(self.second_fault[3]) > 0.0):
                raise ValueError('second_fault must be (thruster, kind, value, delay_s > 0)')
            object.__setattr__(self, 'second_fault', (
                int(self.second_fault[0]), str(self.second_fault[1]),
                float(self.second_fault[2]), float(self.second_fault[3])))
        more = []
        for entry in self.more_faults:
            if len(entry) != 4 or not (math.isfinite(float(entry[3])) and
                                       float(entry[3]) >= 0.0):
                raise ValueError(f'more_faults: each must be (thruster, kind, value, delay_s '
                                 f'>= 0), got {entry!r}')
            thruster, kind, value, delay = int(entry[0]), str(entry[1]), float(entry[2]), \
                float(entry[3])
            if thruster < 0 or kind not in FAULT_TYPES:
                raise ValueError(f'more_faults: {entry!r} needs a thruster index >= 0 and a '
                                 f'kind of {FAULT_TYPES}')
            FaultState.healthy(thruster + 1).with_fault(
                thruster, kind=kind, value=value if kind in ('partial', 'stuck') else None)
            more.append((thruster, kind, value, delay))
        object.__setattr__(self, 'more_faults', tuple(more))

    def _fault_argument(self) -> float | None:
        return self.fault_value if self.fault_type in ('partial', 'stuck') else None

    def fault_events(self, thruster_count: int) -> list:
        """
        Return [(seconds after the first fault, the fault set from then on)], in time order.

        The first entry, at 0, is the first fault and every further fault with delay 0 (one
        sim step); each later one adds the faults of that delay to the set before it.
        """
        later = sorted([*self.more_faults, *([self.second_fault] if self.second_fault else [])],
                       key=lambda entry: entry[3])
        faults = FaultState.healthy(thruster_count).with_fault(
            self.fault_thruster, kind=self.fault_type, value=self._fault_argument())
        events = [(0.0, faults)]
        for thruster, kind, value, delay in later:
            if thruster >= thruster_count:
                raise ValueError(f'fault on thruster {thruster}: the vehicle has '
                                 f'{thruster_count} thrusters')
            faults = faults.with_fault(thruster, kind=kind,
                                       value=value if kind in ('partial', 'stuck') else None)
            if delay <= events[-1][0]:
                events[-1] = (events[-1][0], faults)
            else:
                events.append((delay, faults))
        return events

    def true_faults(self, thruster_count: int, second: bool = False) -> FaultState:
        """Return the fault set at the first fault, or (second) after the last failure."""
        events = self.fault_events(thruster_count)
        return events[-1][1] if second else events[0][1]

    @property
    def fault_count(self) -> int:
        """Return how many faults the scenario injects (the first and every further one)."""
        return 1 + len(self.more_faults) + int(bool(self.second_fault))

    @property
    def conditions(self) -> str:
        """Return 'nominal' or 'mismatch' (any scale factor or current)."""
        nominal = (self.damping_scale == 1.0 and self.thrust_scale == 1.0 and
                   not any(self.current_ned))
        return 'nominal' if nominal else 'mismatch'

    @property
    def scenario_class(self) -> str:
        """Return the class a success share is reported by: fault type, start, conditions."""
        return f'{self.fault_type}/{self.start}/{self.conditions}'


@dataclass(frozen=True)
class FlightResult:
    """The outcome of one flight."""

    method: str
    final_error_m: float
    time_to_near_s: float      # first time after the fault within NEAR_M of the goal, inf
    reached: bool              # final error <= NEAR_M
    feasible: bool             # the usable thrusters can steer in the plane
    replans: int
    strategy: str
    compute_s: float           # wall time of the plan computations
    error: str = ''
    first_plan_error_m: float = math.nan   # the first plan's predicted (noiseless) end error
    # From the fault to the first fault set the recovery was told (< 0: a false alarm before
    # it; NaN: never told), that set, e.g. 'sway partial (efficiency 0.47)', and the kind it
    # gave the faulty thruster ('healthy' if it named others only; '' never told).
    detection_s: float = math.nan
    first_isolation: str = ''
    first_isolation_kind: str = ''
    # (setup, theta, predicted final error) of each first plan, when asked (record_plans).
    plans: tuple = ()
    # The stricter criterion (module docstring): whether the true fault set can hold a
    # position, the largest distance to the goal over the last HOLD_WINDOW_S, the horizontal
    # speed over ground at T, and the verdict.
    holds_position: bool = True
    hold_max_error_m: float = math.nan
    end_speed_mps: float = math.nan
    held: bool = False
    # CPU of everything the method computed (module docstring); a timing, so not compared.
    cpu_s: float = field(default=math.nan, compare=False)
    budget: str = ''           # what bounds its computation, e.g. 'DE 250 generations/plan'
    # From the fault on: the largest |roll| or |pitch|, deg, and distance from the start depth,
    # m (issue #29: a vehicle that levels itself by its metacentric height or its attitude hold
    # stays within a few degrees; one that does neither can flip while its planar error looks
    # perfect).
    max_tilt_deg: float = math.nan
    max_depth_error_m: float = math.nan

    def as_row(self) -> dict:
        """Return a flat, CSV-friendly dict."""
        return {'method': self.method, 'final_error_m': self.final_error_m,
                'time_to_near_s': self.time_to_near_s, 'reached': self.reached,
                'feasible': self.feasible, 'replans': self.replans,
                'strategy': self.strategy, 'compute_s': self.compute_s, 'error': self.error,
                'first_plan_error_m': self.first_plan_error_m,
                'detection_s': self.detection_s, 'first_isolation': self.first_isolation,
                'first_isolation_kind': self.first_isolation_kind,
                'holds_position': self.holds_position,
                'hold_max_error_m': self.hold_max_error_m, 'end_speed_mps': self.end_speed_mps,
                'held': self.held, 'cpu_s': self.cpu_s, 'budget': self.budget,
                'max_tilt_deg': self.max_tilt_deg, 'max_depth_error_m': self.max_depth_error_m}


def holds_position(vehicle: VehicleConfig, faults: FaultState) -> bool:
    """Return whether the thrusters left can stop the vehicle on a point (PlanarAllocation)."""
    return PlanarAllocation(vehicle, faults, FeedbackGains().rcond).holds_position


def attitude_figures(times: np.ndarray, states: np.ndarray, fault_s: float,
                     z_ref: float) -> tuple:
    """Return (max |roll| or |pitch|, deg; max |z - z_ref|, m) of the states from fault_s on."""
    after = states[times >= fault_s - 1e-9]
    if not len(after):
        return math.nan, math.nan
    tilt, depth = tilt_and_depth_error(after, z_ref)
    return float(tilt), float(depth)


def hold_figures(times: np.ndarray, states: np.ndarray, goal_xy, can_hold: bool,
                 window_s: float = HOLD_WINDOW_S, near_m: float = NEAR_M,
                 speed_mps: float = HOLD_SPEED_MPS) -> tuple:
    """
    Return (largest distance to the goal over the last window_s, speed at the end, held).

    times (N,) s, states (N, state size) true; held as the module docstring says: the final
    distance within near_m and, when can_hold, the whole window within near_m and the
    horizontal speed over ground at the end below speed_mps.
    """
    times = np.asarray(times, dtype=float)
    states = np.asarray(states, dtype=float)
    if times.ndim != 1 or states.ndim != 2 or len(times) != len(states) or not len(times):
        raise ValueError('times (N,) and states (N, state size) must have one row per time')
    if not (window_s >= 0.0 and near_m > 0.0 and speed_mps >= 0.0):
        raise ValueError('window_s, speed_mps must be >= 0 and near_m > 0')
    distances = np.linalg.norm(states[:, :2] - np.asarray(goal_xy, dtype=float)[:2], axis=1)
    window = times >= times[-1] - window_s - 1e-9
    worst = float(np.max(distances[window]))
    end = states[-1]
    rotation = dynamics.quaternion_to_rotation(end[dynamics.STATE_QUATERNION])
    speed = float(np.linalg.norm((rotation @ end[dynamics.STATE_LINEAR_VELOCITY])[:2]))
    arrived = bool(distances[-1] <= near_m)
    held = arrived and (not can_hold or (worst <= near_m and speed <= speed_mps))
    return worst, speed, held


def method_budget(method: str, settings: ExecutiveSettings | None, generations: int,
                  flown_spec=None) -> str:
    """Return what bounds a method's computation in a flight, for the tables."""
    if settings is None:
        return 'no planning'
    parts = [f'DE {generations} generations/plan, no wall deadline' +
             (', LM to its iteration budget' if settings.planner.refine else '')
             if settings.searches_policies else 'no policy search']
    mpc = getattr(flown_spec, 'settings', None)
    if hasattr(mpc, 'max_iterations'):
        wall = 'no wall budget' if getattr(mpc, 'deterministic', True) else \
            f'{getattr(mpc, "solve_budget_s", math.nan):g} s wall/solve'
        parts.append(f'NMPC {mpc.max_iterations} iterations/warm solve, '
                     f'{getattr(mpc, "cold_max_iterations", "?")} cold, {wall}')
    return '; '.join(parts)


SENSOR_NOISE = (POSITION_NOISE_M, ORIENTATION_NOISE_RAD, LINEAR_VELOCITY_NOISE,
                ANGULAR_VELOCITY_NOISE)


def measured_state(state: np.ndarray, rng: np.random.Generator,
                   noise_std: tuple = SENSOR_NOISE) -> np.ndarray:
    """
    Return the odometry of a state: sensor noise, rotors unmeasured.

    noise_std: (position m, roll/pitch/yaw rad, linear velocity m/s, angular velocity rad/s),
    by default the mock vehicle's defaults.
    """
    position, orientation, linear, angular = noise_std
    measured = np.array(state)
    measured[dynamics.STATE_POSITION] += rng.normal(0.0, position, 3)
    euler = dynamics.quaternion_to_euler(state[dynamics.STATE_QUATERNION])
    measured[dynamics.STATE_QUATERNION] = dynamics.euler_to_quaternion(
        *(euler + rng.normal(0.0, orientation, 3)))
    measured[dynamics.STATE_LINEAR_VELOCITY] += rng.normal(0.0, linear, 3)
    measured[dynamics.STATE_ANGULAR_VELOCITY] += rng.normal(0.0, angular, 3)
    measured[dynamics.STATE_ROTOR_OFFSET:] = 0.0
    return measured


def method_values(method: str, overrides: dict | None = None) -> dict:
    """Return the full, checked parameter set a method flies with."""
    if method not in METHODS:
        raise ValueError(f'method must be one of {METHODS}, got {method!r}')
    return with_overrides({**METHOD_PARAMETERS.get(method, {}), **(overrides or {})})


def fly_method(scenario: FlightScenario, method: str, overrides: dict | None = None,
               vehicle: VehicleConfig | None = None, record_plans: bool = False) -> FlightResult:
    """
    Fly one scenario with one method; see the module docstring.

    overrides: recovery-node parameter values (recovery_parameters.PARAMETERS names).
    record_plans: keep each first plan in the result (campaigns export them as a plan
    library). fly_trajectory() also returns the true trajectory.
    """
    return fly_trajectory(scenario, method, overrides, vehicle, record_plans)[0]


def fly_trajectory(scenario: FlightScenario, method: str, overrides: dict | None = None,
                   vehicle: VehicleConfig | None = None, record_plans: bool = False) -> tuple:
    """Fly one scenario; return (FlightResult, times (N,), true states (N, state size))."""
    values = method_values(method, overrides)
    model = vehicle or load_default_vehicle()
    n = model.thruster_count
    if scenario.fault_thruster >= n:
        raise ValueError(f'fault_thruster {scenario.fault_thruster} is not a thruster of '
                         f'{model.name} ({n} thrusters)')
    truth = perturbed_vehicle(model, scenario.damping_scale, scenario.thrust_scale)
    events = scenario.fault_events(n)
    final_faults = events[-1][1]
    # The truth steps compiled (rollout.simulate_step's twin), rebuilt when its faults change.
    stepped_faults, truth_step = None, None
    # Judged on the whole set: faults only add up, so the last set is the least steerable.
    horizontal = [j for j in model.indices_in_group('horizontal')
                  if final_faults.controllable()[j]]
    feasible = horizontal_rank(model, horizontal) >= 2
    rng = np.random.default_rng(scenario.seed)
    sensor_rng = np.random.default_rng([scenario.seed, 1])
    dt = 1.0 / values['control_rate_hz']
    current = np.array(scenario.current_ned)
    goal = np.array([*scenario.goal, START_POSITION[2]])
    state = initial_state(model, position=START_POSITION)
    nominal = NominalController(model)
    fault_s = CRUISE_S if scenario.start == 'cruising' else 0.0
    known_s = fault_s + scenario.detection_latency_s

    executive, settings = None, None
    generations = min(values['max_generations'], scenario.search_generations)
    if method in METHOD_PARAMETERS:
        settings = ExecutiveSettings.from_values({**values, 'max_generations': generations})
        planner = replace(settings.planner, search=replace(
            settings.planner.search, deadline_s=math.inf))
        settings = replace(settings, planner=planner)
        executive = RecoveryExecutive(model, settings, library_size=0)
    lead = (values['deadline_s'] + values['start_margin_s'])
    flown_s = lead + (values['horizon_s'] if executive is not None else scenario.duration_s)
    end_s = known_s + flown_s

    times, states = [0.0], [state]
    compute_s = cpu_s = 0.0
    first_plan_error = math.nan
    plans: list = []
    time_to_near = math.inf
    event_s = [fault_s + delay for delay, _ in events]

    def set_at(t: float, lag: float) -> FaultState:
        """Return the fault set of the last event at least `lag` before t (healthy before)."""
        current = FaultState.healthy(n)
        for when, event_faults in zip(event_s, (f for _, f in events)):
            if t >= when + lag - 1e-9:
                current = event_faults
        return current
    # What the recovery has been told: by the latency model, or by the fault monitor.
    detector = FaultDetector(model) if scenario.detection == 'monitor' else None
    thrust_rng = np.random.default_rng([scenario.seed, 2])
    if detector is not None:
        # The monitor has watched the vehicle at rest before the goal came, past its settling
        # time (a vehicle is powered up long before a mission leg), so a fault at t = 0 is
        # not hidden by the detector's own start.
        for j in range(-int(round(MONITOR_WARM_S / dt)), 1):
            sent = np.clip(thrust_rng.normal(0.0, scenario.command_noise_std, n),
                           model.command_min, model.command_max)
            detector.update(j * dt, sent, thrust_rng.normal(0.0, THRUST_NOISE_N, n))
    told = FaultState.healthy(n)
    told_s, first_isolation, first_kind = math.nan, '', ''
    pilot = None
    k = 0
    while k < int(round(end_s / dt)):
        t = k * dt
        k += 1
        odometry = measured_state(state, sensor_rng)
        if detector is not None:
            telling = detector.faults
        else:
            telling = set_at(t, scenario.detection_latency_s) if t >= known_s - 1e-9 \
                else told
        cpu_started = time.process_time()
        update = telling != told
        if update:
            if math.isnan(told_s):
                told_s, first_isolation = t, describe_faults(telling, model.thruster_names)
                first_kind = telling.kind(scenario.fault_thruster)
                end_s = max(end_s, t + flown_s)
            told = telling
            if method == 'pinv':
                pilot = NominalController.for_faults(model, told)
        if math.isnan(told_s) or method == 'none':
            command = nominal.command(odometry, goal)
        elif pilot is not None:
            command = pilot.command(odometry, goal)
        else:
            if update and told_s == t:
                executive.on_goal(t, goal)
                executive.on_odometry(t, odometry)
                executive.on_faults(t, told)
            else:
                if update:
                    executive.on_faults(t, told)
                executive.on_odometry(t, odometry)
            tick = executive.tick(t)
            for request in executive.take_requests():
                started = time.perf_counter()
                plan, failure = run_request(executive, request, t)
                compute_s += time.perf_counter() - started
                if plan is not None and request.kind == PlanKind.PLAN:
                    first_plan_error = plan.predicted_final_error
                    if record_plans:
                        plans.append((plan.setup, plan.theta, plan.predicted_final_error))
                executive.on_plan_result(t, request, plan, failure)
            executive.take_events()
            command = np.zeros(n) if tick is None else tick
        cpu_s += time.process_time() - cpu_started
        noisy = command + rng.normal(0.0, scenario.command_noise_std, n) \
            if scenario.command_noise_std > 0.0 else command
        true_faults = set_at(t, 0.0)
        if true_faults != stepped_faults:
            stepped_faults, truth_step = true_faults, CompiledStep(truth, true_faults)
        state = truth_step.step(state, noisy, dt, current)
        if detector is not None:
            # thruster_state as the mock vehicle publishes it (mock_vehicle_node._step).
            sent = np.clip(noisy, model.command_min, model.command_max)
            thrust = thruster_forces(truth, true_faults, state[dynamics.STATE_ROTOR_OFFSET:])
            detector.update(t + dt, sent, thrust + thrust_rng.normal(0.0, THRUST_NOISE_N, n))
        times.append(t + dt)
        states.append(state)
        if t + dt >= fault_s and math.isinf(time_to_near) and \
                np.linalg.norm(state[:2] - goal[:2]) <= NEAR_M:
            time_to_near = t + dt - fault_s
    final_error = float(np.linalg.norm(state[:2] - goal[:2]))
    times, states = np.array(times), np.array(states)
    can_hold = feasible and holds_position(model, final_faults)
    hold_max, end_speed, held = hold_figures(times, states, goal[:2], can_hold)
    tilt_deg, depth_error = attitude_figures(times, states, fault_s, START_POSITION[2])
    replans = executive.status(end_s)['replans'] if executive is not None else 0
    strategy = {'none': 'nominal', 'pinv': 'pinv'}.get(method, values['strategy'])
    if executive is not None and executive.active is not None:
        strategy = executive.active.plan.strategy_label or strategy
    error = ''
    if executive is not None and executive.mode == Mode.FAILED:
        error = executive.reason
    flown_spec = executive.active.plan.feedback if executive is not None and \
        executive.active is not None else None
    result = FlightResult(method=method, final_error_m=final_error,
                          time_to_near_s=time_to_near, reached=final_error <= NEAR_M,
                          feasible=feasible, replans=replans, strategy=strategy,
                          compute_s=compute_s, error=error,
                          first_plan_error_m=first_plan_error, plans=tuple(plans),
                          detection_s=told_s - fault_s, first_isolation=first_isolation,
                          first_isolation_kind=first_kind, holds_position=can_hold,
                          hold_max_error_m=hold_max, end_speed_mps=end_speed, held=held,
                          cpu_s=cpu_s, max_tilt_deg=tilt_deg, max_depth_error_m=depth_error,
                          budget=method_budget(method, settings, generations, flown_spec))
    return result, times, states
