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
The demo's comparison: the plan's candidates re-run, and five ways to fly the recovery.

ROS-free: everything here works from the `recovery/plan` JSON, the parameters of the nodes (read
from their parameter services) and the odometry the demo recorded, with the core simulation.

Noisy runs of the candidates (Figs. 3 and 4): the plan's start state and candidate parameters on
the recovery node's own model (nominal vehicle, the faults it was told), re-simulated M times
with core.rollout.command_noise(setup, M, sigma, seed) at the node's noise_std and seed, i.e.
exactly the runs the node scored (recompute_candidates checks that its table comes out the
same).

Comparison: the same M noisy runs from the plan's start state (the state the planning model
predicts for the moment the plan starts), over the plan's horizon T at its step dt, flown under
the conditions the mock vehicle really had (RunConditions, read from its parameters): its model
mismatch (damping_scale on the linear and quadratic damping, thrust_scale on every thruster's
maximum thrust, as mock_vehicle_node.truth_model), its constant current (current_north,
current_east) and its command noise (command_noise_std, drawn like the node's noise with the
node's seed), with every fault the demo injected (the whole set, from the plan start). Each
controller computes its commands on the onboard model (nominal vehicle, the faults the monitor
reported); the physics is the truth.
  (a) no recovery: NominalController with every thruster assumed usable, while the failed one
      gives no thrust (the nominal controller keeps commanding it);
  (b) re-allocation: the re-allocation feedback law (core/feedback.ReallocationFeedback, what
      strategy:=reallocation flies and bench_scenarios' method (b)) over the thrusters the
      reported faults leave controllable: partial and inverted ones with their gain, a stuck
      one's wrench compensated (the old pseudo-inverse baseline deadlocked from rest, #10);
  (c) the top-1 DE policy by noiseless cost (candidate rank 1), open loop;
  (d) the covariance-selected policy (the rank the node selected), open loop;
  (e) the recovery as it flew: the mock vehicle's odometry over the recovery, n = 1;
  (f) the NMPC (core/control/mpc.py), synchronous, on the nominal model with the reported
      faults, through the first --mpc-runs of the same noise (0 by default: ~30 s of CPU a run).
Every row flies the same loop (rollout.loop_rollout at the plan's dt) through the same command
noise and sees the same odometry noise (the mock's position, orientation and velocity noise,
one sequence per run shared by the rows): (a), (b) and (f) are closed-loop, (c) and (d)
open-loop time-dependent policies with the depth hold from the odometry, as the recovery node
flies its first plan. Each row says its number of runs n (M for (a)-(d), --mpc-runs for (f),
1 for (e)); when the node selected rank 1, (c) and (d) are the same policy, and the rows say
so (`same_as`). Metrics per method over its runs: final distance to the target at T (mean, 95th
percentile with linear interpolation), the share of runs ending within epsilon and within the
near radius (0.2 m), and the time to target: the first time within the near radius, a run that
never gets there counting T (as eq. 5 counts the horizon for the epsilon radius).
"""

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
import math
import multiprocessing
from typing import Any, Sequence

from auv_fault_recovery.core.control import NominalController, ReallocationFeedback
from auv_fault_recovery.core.model import FaultState, perturbed_vehicle, VehicleConfig
from auv_fault_recovery.core.planning import COVARIANCE_METRICS, score_candidates
from auv_fault_recovery.core.recovery import measured_state
from auv_fault_recovery.core.sim import batched_rollout, command_noise, depth_hold_command, \
    loop_rollout, ROLE_DEPTH_HOLD, RolloutSetup
from auv_fault_recovery.demo.analysis import flown_metrics, injected_fault_state, recovery_plan
import numpy as np

METHODS = (
    ('a', 'no_recovery', '(a) no recovery (nominal controller, all thrusters)'),
    ('b', 'reallocation', '(b) re-allocation feedback'),
    ('c', 'de_top1', '(c) DE top-1 by noiseless cost'),
    ('d', 'covariance_selected', '(d) covariance-selected policy'),
    ('e', 'as_flown', '(e) the recovery as flown (n = 1)'),
)
MPC_METHOD = ('f', 'mpc', '(f) NMPC (core/control/mpc.py), closed loop')
# The sensor noise's random stream (beside the command noise's): numpy seed [seed, 7, run].
SENSOR_STREAM = 7
# The mock vehicle's odometry noise parameters, in RunConditions.sensor_noise's order.
SENSOR_PARAMETERS = ('position_noise_std', 'orientation_noise_std', 'linear_velocity_noise_std',
                     'angular_velocity_noise_std')


def truth_vehicle(vehicle: VehicleConfig, damping_scale: float,
                  thrust_scale: float) -> VehicleConfig:
    """
    Return the vehicle the mock vehicle simulates: damping and maximum thrust scaled.

    core.uncertainty.perturbed_vehicle, the mismatch model of the planner's robustness runs,
    of the flights (closed_loop) and of the mock vehicle (mock_vehicle_node.truth_model).
    """
    if damping_scale == 1.0 and thrust_scale == 1.0:
        return vehicle
    return perturbed_vehicle(vehicle, damping_scale=damping_scale, thrust_scale=thrust_scale,
                             added_mass_scale=1.0)


@dataclass(frozen=True)
class RunConditions:
    """What the mock vehicle really had: model mismatch, current, command noise, the fault."""

    damping_scale: float = 1.0
    thrust_scale: float = 1.0
    current_north: float = 0.0          # m/s
    current_east: float = 0.0           # m/s
    command_noise_std: float = 0.0      # on the normalised commands
    faults: FaultState | None = None    # every injected fault; None: the reported ones
    # The odometry's noise std (position m, roll/pitch/yaw rad, linear m/s, angular rad/s):
    # what every row's controller sees instead of the true state, as the recovery did.
    sensor_noise: tuple = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        """Validate: positive finite scales, finite current, noise >= 0."""
        for name in ('damping_scale', 'thrust_scale'):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be > 0, got {value!r}')
        for name in ('current_north', 'current_east'):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f'{name} must be finite')
        if not (math.isfinite(self.command_noise_std) and self.command_noise_std >= 0.0):
            raise ValueError(f'command_noise_std must be >= 0, got {self.command_noise_std!r}')
        noise = tuple(float(x) for x in self.sensor_noise)
        if len(noise) != 4 or not all(math.isfinite(x) and x >= 0.0 for x in noise):
            raise ValueError(f'sensor_noise must be 4 stds >= 0, got {self.sensor_noise!r}')
        object.__setattr__(self, 'sensor_noise', noise)

    @classmethod
    def from_record(cls, record: dict, thruster_count: int) -> 'RunConditions':
        """Return the conditions of a run: the mock's parameters, the whole injected set."""
        mock = record.get('mock_parameters', {})
        faults = injected_fault_state(record, thruster_count)
        return cls(damping_scale=float(mock.get('damping_scale', 1.0)),
                   thrust_scale=float(mock.get('thrust_scale', 1.0)),
                   current_north=float(mock.get('current_north', 0.0)),
                   current_east=float(mock.get('current_east', 0.0)),
                   command_noise_std=float(mock.get('command_noise_std', 0.0)), faults=faults,
                   sensor_noise=tuple(float(mock.get(name, 0.0)) for name in SENSOR_PARAMETERS))

    @property
    def current_ned(self) -> np.ndarray | None:
        """Return the current (north, east, down) in m/s, None when there is none."""
        current = np.array([self.current_north, self.current_east, 0.0])
        return current if np.any(current) else None

    def true_faults(self, believed: FaultState) -> FaultState:
        """Return the faults of the physics: the injected one, else the believed one."""
        return believed if self.faults is None else self.faults

    @property
    def sensed(self) -> bool:
        """Return whether the controllers see a noisy odometry."""
        return any(self.sensor_noise)

    def describe(self) -> str:
        """Return the conditions in a few words, for the comparison's title."""
        position, _, velocity, _ = self.sensor_noise
        return (f'damping x {self.damping_scale:g}, thrust x {self.thrust_scale:g}, current '
                f'({self.current_north:g}, {self.current_east:g}) m/s N/E, command noise '
                f'sigma {self.command_noise_std:g}, odometry noise {position:g} m, '
                f'{velocity:g} m/s')

    def as_dict(self) -> dict:
        """Return the conditions as JSON-friendly numbers."""
        return {'damping_scale': self.damping_scale, 'thrust_scale': self.thrust_scale,
                'current_north': self.current_north, 'current_east': self.current_east,
                'command_noise_std': self.command_noise_std,
                'sensor_noise': list(self.sensor_noise),
                'faults': None if self.faults is None else
                [self.faults.kind(i) for i in range(self.faults.thruster_count)]}


@dataclass(frozen=True)
class CandidateRuns:
    """Noiseless and noisy runs of the plan's candidates, candidates in noiseless rank order."""

    noiseless_paths: np.ndarray      # (n, K + 1, 2)
    noisy_paths: np.ndarray          # (n, M, K + 1, 2)
    final_positions: np.ndarray      # (n, M, 2)
    time_to_target: np.ndarray       # (n, M), inf where never within epsilon
    table: Any                       # core.robustness.RobustnessTable of the recomputation


def plan_setup(plan: dict, vehicle: VehicleConfig, faults: FaultState,
               velocity_weight: float, tolerance: float) -> RolloutSetup:
    """Return the RolloutSetup a `recovery/plan` message was computed for."""
    for key in ('start_state', 'target', 'horizon_s', 'dt_s', 'fourier_order', 'driven'):
        if key not in plan:
            raise ValueError(f'the plan has no {key!r}')
    return RolloutSetup(vehicle, faults, tuple(plan['start_state']), tuple(plan['target']),
                        horizon=float(plan['horizon_s']), dt=float(plan['dt_s']),
                        velocity_weight=float(velocity_weight), tolerance=float(tolerance),
                        basis_order=int(plan['fourier_order']),
                        driven=tuple(int(j) for j in plan['driven']),
                        basis_horizon=plan.get('basis_horizon_s'),
                        basis_offset=float(plan.get('basis_offset_s', 0.0)),
                        current=tuple(float(c) for c in plan.get('current_ned', (0.0, 0.0, 0.0))))


def plan_thetas(plan: dict, setup: RolloutSetup) -> np.ndarray:
    """Return the candidates' parameters (n, P) of a plan, in noiseless rank order."""
    thetas = np.asarray(plan.get('candidate_thetas', []), dtype=float)
    if thetas.ndim != 2 or thetas.shape[0] < 1 or thetas.shape[1] != setup.parameter_count:
        raise ValueError(f'candidate_thetas must be (n, {setup.parameter_count}), got '
                         f'{thetas.shape}')
    return thetas


def recompute_candidates(setup: RolloutSetup, thetas: np.ndarray, runs: int, sigma: float,
                         seed: int, alpha: float, metric: str = 'product',
                         near: float = 0.2) -> CandidateRuns:
    """
    Re-run every candidate noiseless and M times noisy, as the planner does; score them.

    As in core.planner.plan_recovery: the same noise sequences for every candidate, and only
    candidates whose noiseless run ends within `near` may be selected (all when none does).
    """
    if metric not in COVARIANCE_METRICS:
        raise ValueError(f'covariance metric must be one of {COVARIANCE_METRICS}')
    n = thetas.shape[0]
    clean = batched_rollout(setup, thetas, record=True)
    noise = command_noise(setup, runs, sigma, seed)
    noisy = batched_rollout(setup, np.repeat(thetas, runs, axis=0),
                            np.tile(noise, (n, 1, 1)), record=True)
    finals = noisy.final_state[:, :2].reshape(n, runs, 2)
    times = noisy.time_to_target.reshape(n, runs)
    target = np.array(setup.target)
    eligible = np.linalg.norm(clean.final_state[:, :2] - target, axis=1) <= near
    table = score_candidates(finals, times, target, setup.horizon, setup.tolerance, alpha,
                             costs=clean.cost, metric=metric, near=near, eligible=eligible)
    return CandidateRuns(noiseless_paths=clean.states[:, :, :2],
                         noisy_paths=noisy.states[:, :, :2].reshape(n, runs, -1, 2),
                         final_positions=finals, time_to_target=times, table=table)


def table_deviation(plan_rows: Sequence[dict], table: Any) -> float:
    """Return the largest difference between the plan's and a recomputed candidate table."""
    columns = ('mean_final_error', 'share_within_tolerance', 'share_within_near',
               'mean_time_to_target', 'score')
    recomputed = [c.as_row() for c in table.candidates]
    if len(recomputed) != len(plan_rows):
        return math.inf
    return max((abs(float(a[k]) - float(b[k])) for a, b in zip(plan_rows, recomputed)
                for k in columns), default=0.0)


def _parallel(function, chunks: Sequence[tuple], jobs: int) -> np.ndarray:
    """Return function(*chunk) of every chunk, concatenated; jobs > 1: spawned processes."""
    if jobs <= 1 or len(chunks) <= 1:
        return np.concatenate([function(*chunk) for chunk in chunks])
    context = multiprocessing.get_context('spawn')   # never fork a process running DDS
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
        futures = [pool.submit(function, *chunk) for chunk in chunks]
        return np.concatenate([f.result() for f in futures])


def _split(noise: np.ndarray, jobs: int, conditions: 'RunConditions', seed: int) -> list:
    """Return [(chunk of the noise, its sensing argument of _truth_paths)], jobs chunks."""
    jobs = max(1, min(int(jobs), noise.shape[0]))
    chunks, first = [], 0
    for chunk in np.array_split(noise, jobs):
        chunks.append((chunk, (conditions.sensor_noise, int(seed), first)
                       if conditions.sensed else ()))
        first += chunk.shape[0]
    return chunks


def _on_odometry(command_at, sensing: tuple, run: int):
    """Return command_at fed the odometry of run `run` (sensing: stds, seed, first run)."""
    stds, seed, first = sensing
    rng = np.random.default_rng([seed, SENSOR_STREAM, first + run])
    return lambda k, state: command_at(k, measured_state(state, rng, stds))


def _truth_paths(setup: RolloutSetup, truth: VehicleConfig, faults: FaultState,
                 current_ned: np.ndarray | None, noise: np.ndarray, command_at,
                 reset=None, sensing: tuple = ()) -> np.ndarray:
    """
    Fly command_at(k, state) through each noise sequence on the truth; (M, K + 1, 2) paths.

    The controller (command_at, computed on the setup's model) sees the odometry: the true
    state with sensing = (sensor noise stds, seed, first run index) put on it, the same
    sequence of sensor noise in run m for every row; () the true state. The physics is the
    truth vehicle with the true faults in the current (rollout.loop_rollout on the setup with
    those put in). reset() before each run.
    """
    current = (0.0, 0.0, 0.0) if current_ned is None else tuple(current_ned)
    flown = setup.with_changes(vehicle=truth, faults=faults, driven=(), current=current)
    paths = np.empty((noise.shape[0], setup.steps + 1, 2))
    for m in range(noise.shape[0]):
        if reset is not None:
            reset()
        controller = _on_odometry(command_at, sensing, m) if sensing else command_at
        paths[m] = loop_rollout(flown, controller, noise[m]).states[:, :2]
    return paths


def _feedback_paths(setup: RolloutSetup, truth: VehicleConfig, faults: FaultState,
                    goal: np.ndarray, noise: np.ndarray, usable_faults: FaultState | None,
                    current_ned: np.ndarray | None, sensing: tuple = ()) -> np.ndarray:
    """
    Fly a feedback controller through each noise sequence; return (M, K + 1, 2) paths.

    usable_faults None: the nominal controller, every thruster assumed usable (a); else the
    re-allocation law over the thrusters those faults leave controllable (b).
    """
    model, dt = setup.vehicle, setup.dt
    if usable_faults is None:
        nominal = NominalController(model)
        reset, command = nominal.reset, lambda k, state: nominal.command(state, goal)
    else:
        law = ReallocationFeedback(model, usable_faults, tuple(goal), float(goal[2]))
        reset, command = law.reset, lambda k, state: law.command(k * dt, state)
    return _truth_paths(setup, truth, faults, current_ned, noise, command, reset, sensing)


def feedback_paths(setup: RolloutSetup, goal_z: float, noise: np.ndarray, reallocate: bool,
                   jobs: int = 1, conditions: RunConditions | None = None,
                   seed: int = 0) -> np.ndarray:
    """
    Return the (M, K + 1, 2) paths of a feedback controller through M noise sequences.

    reallocate: False is baseline (a), the nominal controller with every thruster in the
    allocation; True is (b), the re-allocation law (core/control/feedback.py, as
    strategy:=reallocation flies it) over the thrusters the reported faults leave controllable. The
    controller works on the setup's model; the physics has the conditions' truth vehicle, fault and
    current (the setup's own model and faults when conditions is None), and sees the odometry
    with the conditions' sensor noise (seeded by seed and the run). jobs > 1 splits the runs
    over spawned processes (the loop is pure Python).
    """
    conditions = conditions or RunConditions()
    truth = truth_vehicle(setup.vehicle, conditions.damping_scale, conditions.thrust_scale)
    goal = np.array([setup.target[0], setup.target[1], float(goal_z)])
    usable = setup.faults if reallocate else None
    faults = conditions.true_faults(setup.faults)
    return _parallel(_feedback_paths,
                     [(setup, truth, faults, goal, chunk, usable, conditions.current_ned, sensing)
                      for chunk, sensing in _split(noise, jobs, conditions, seed)], jobs)


def _policy_paths(setup: RolloutSetup, theta: np.ndarray, noise: np.ndarray,
                  truth: VehicleConfig, faults: FaultState,
                  current_ned: np.ndarray | None, sensing: tuple = ()) -> np.ndarray:
    """Fly one open-loop policy (setup's commands) on another physics; (M, K + 1, 2) paths."""
    driven = list(setup.driven)
    driven_commands = setup.driven_commands(theta, setup.step_times())     # (K, driven)
    hold = [j for j, role in enumerate(setup.roles) if role == ROLE_DEPTH_HOLD]

    def command_at(k: int, state: np.ndarray) -> np.ndarray:
        command = np.zeros(setup.vehicle.thruster_count)
        command[driven] = driven_commands[k]
        for j in hold:
            command[j] = depth_hold_command(setup, state, j)
        return command
    return _truth_paths(setup, truth, faults, current_ned, noise, command_at, None, sensing)


def policy_paths(setup: RolloutSetup, theta: np.ndarray, noise: np.ndarray,
                 conditions: RunConditions | None = None, jobs: int = 1,
                 seed: int = 0) -> np.ndarray:
    """
    Return the (M, K + 1, 2) paths of one open-loop policy through M noise sequences.

    The batched kernel flies them on the setup's own model (conditions None, or the model's),
    and under other conditions (its vehicle and current) when the injected fault is the one
    reported and the odometry is noiseless; otherwise a plain loop with the policy's commands
    (and the depth hold, from the odometry) computed on the setup's model and the physics of
    the conditions.
    """
    conditions = conditions or RunConditions()
    truth = truth_vehicle(setup.vehicle, conditions.damping_scale, conditions.thrust_scale)
    faults = conditions.true_faults(setup.faults)
    current = conditions.current_ned
    model = truth is setup.vehicle and current is None
    if faults == setup.faults and not conditions.sensed:
        # The kernel flies the truth exactly: the policy's commands do not depend on the
        # vehicle, and the depth hold's gains and faults are the same (tested against the loop).
        flown = setup if model else setup.with_changes(
            vehicle=truth, driven=setup.driven,
            current=(0.0, 0.0, 0.0) if current is None else tuple(current))
        runs = noise.shape[0]
        result = batched_rollout(flown, np.repeat(np.asarray(theta)[None, :], runs, axis=0),
                                 noise, record=True)
        return result.states[:, :, :2]
    return _parallel(_policy_paths,
                     [(setup, np.asarray(theta), chunk, truth, faults, current, sensing)
                      for chunk, sensing in _split(noise, jobs, conditions, seed)], jobs)


def outcome_metrics(paths: np.ndarray, target: Sequence[float], tolerance: float,
                    near: float, dt: float) -> dict:
    """
    Return the comparison metrics of M runs, paths (M, K + 1, 2) sampled every dt.

    final error at the last sample; time to target = first sample within `near`, T (the last
    sample's time) for a run that never gets there.
    """
    paths = np.asarray(paths, dtype=float)
    if paths.ndim != 3 or paths.shape[2] != 2 or paths.shape[1] < 2:
        raise ValueError(f'paths must be (M, K + 1, 2), got {paths.shape}')
    distance = np.linalg.norm(paths - np.asarray(target, dtype=float), axis=2)
    final = distance[:, -1]
    horizon = (paths.shape[1] - 1) * dt
    within = distance <= near
    arrived = within.any(axis=1)
    first = np.where(arrived, within.argmax(axis=1) * dt, horizon)
    return {
        'runs': int(paths.shape[0]),
        'final_error_mean_m': float(final.mean()),
        'final_error_p95_m': float(np.percentile(final, 95)),
        'final_error_max_m': float(final.max()),
        'share_within_tolerance': float(np.mean(final <= tolerance)),
        'share_within_near': float(np.mean(final <= near)),
        'share_ever_near': float(np.mean(arrived)),
        'time_to_near_mean_s': float(first.mean()),
    }


def _mpc_paths(setup: RolloutSetup, truth: VehicleConfig, faults: FaultState,
               goal: np.ndarray, noise: np.ndarray,
               current_ned: np.ndarray | None, sensing: tuple = ()) -> np.ndarray:
    """Fly core.mpc.NmpcController (synchronous) through each noise sequence; (M, K + 1, 2)."""
    from auv_fault_recovery.core.control import NmpcController
    # Like (a)-(d), the controller knows the nominal model and the reported faults, not the
    # current (its disturbance estimate stays zero); it plans to the mission end, as the
    # matrix's NMPC does (#28).
    controller = NmpcController(setup.vehicle, setup.faults, goal, z_ref=float(setup.start[2]),
                                mission_end_s=setup.horizon)
    try:
        return _truth_paths(setup, truth, faults, current_ned, noise,
                            lambda k, state: controller.command(k * setup.dt, state),
                            controller.reset, sensing)
    finally:
        controller.close()


def mpc_paths(setup: RolloutSetup, goal_z: float, noise: np.ndarray, jobs: int = 1,
              conditions: RunConditions | None = None, seed: int = 0) -> np.ndarray:
    """Return the (M, K + 1, 2) paths of the NMPC (row f) under the conditions, as (a)-(b)."""
    conditions = conditions or RunConditions()
    truth = truth_vehicle(setup.vehicle, conditions.damping_scale, conditions.thrust_scale)
    goal = np.array([setup.target[0], setup.target[1], float(goal_z)])
    return _parallel(_mpc_paths,
                     [(setup, truth, conditions.true_faults(setup.faults), goal, chunk,
                       conditions.current_ned, sensing)
                      for chunk, sensing in _split(noise, jobs, conditions, seed)], jobs)


def compare(setup: RolloutSetup, thetas: np.ndarray, selected_rank: int, goal_z: float,
            runs: int, seed: int, near: float, conditions: RunConditions | None = None,
            jobs: int = 1, flown: tuple | None = None, mpc_runs: int = 0) -> tuple:
    """
    Return (rows, paths) of the comparison (a)-(e); see the module docstring.

    rows: one dict per method (key, name, label, the outcome_metrics); paths: name -> (M, K + 1,
    2). The noise: command_noise(setup, runs, conditions.command_noise_std, seed), the same for
    (a)-(d). flown: (metrics, (N, 2) path) of the run as flown, row (e); None leaves it out.
    mpc_runs > 0 adds row (f), the NMPC through the first mpc_runs of the same sequences.
    """
    if not (1 <= selected_rank <= thetas.shape[0]):
        raise ValueError(f'selected rank {selected_rank} is not in 1..{thetas.shape[0]}')
    conditions = conditions or RunConditions()
    noise = command_noise(setup, runs, conditions.command_noise_std, seed)
    paths = {
        'no_recovery': feedback_paths(setup, goal_z, noise, False, jobs, conditions, seed),
        'reallocation': feedback_paths(setup, goal_z, noise, True, jobs, conditions, seed),
        'de_top1': policy_paths(setup, thetas[0], noise, conditions, jobs, seed),
        'covariance_selected': policy_paths(setup, thetas[selected_rank - 1], noise,
                                            conditions, jobs, seed),
    }
    rows = []
    for key, name, label in METHODS:
        row = {'key': key, 'name': name, 'label': label}
        if name == 'de_top1':
            row['rank'] = 1
        elif name == 'covariance_selected':
            row['rank'] = int(selected_rank)
            if selected_rank == 1:
                row['same_as'] = 'c'        # the noiseless best was selected: one policy
        if name == 'as_flown':
            if flown is None:
                continue
            metrics, path = flown
            paths[name] = np.asarray(path, dtype=float)[None]
            row.update(metrics)
        else:
            row.update(outcome_metrics(paths[name], setup.target, setup.tolerance, near,
                                       setup.dt))
        rows.append(row)
    if mpc_runs > 0:
        key, name, label = MPC_METHOD
        paths[name] = mpc_paths(setup, goal_z, noise[:mpc_runs], jobs, conditions, seed)
        row = {'key': key, 'name': name, 'label': label}
        row.update(outcome_metrics(paths[name], setup.target, setup.tolerance, near, setup.dt))
        rows.append(row)
    return rows, paths


@dataclass
class Analysis:
    """What the report computes from a run: the plan's problem, re-runs and the comparison."""

    plan: dict
    setup: RolloutSetup
    thetas: np.ndarray
    near: float
    noiseless_errors: np.ndarray            # (n,) final distance of each candidate, noiseless
    conditions: RunConditions | None = None  # the mock vehicle's, for the comparison
    runs: CandidateRuns | None = None       # the node's noisy runs, recomputed
    deviation: float = math.nan             # largest difference to the node's table
    rows: list | None = None                # comparison (a)-(e)
    paths: dict | None = None
    seed: int = 0
    notes: tuple = ()                       # what the comparison leaves out, and why

    @property
    def comparison_noise_std(self) -> float:
        """Return the comparison's command noise sigma (the mock vehicle's)."""
        return math.nan if self.conditions is None else self.conditions.command_noise_std


def flown_run(record: dict, result: dict, setup: RolloutSetup, near: float) -> tuple | None:
    """Return (metrics, (N, 2) path) of the recovery as flown (row e), None without a plan."""
    start, end = result.get('plan_start_s'), result.get('plan_end_s')
    if start is None or end is None or not math.isfinite(result.get('final_error_m', math.nan)):
        return None
    odometry = record.get('odometry', [])
    try:
        metrics = flown_metrics(odometry, start, end, result['final_error_m'], setup.target,
                                setup.tolerance, near, setup.horizon)
    except ValueError:
        return None
    path = [row[1:3] for row in odometry if start <= row[0] <= end]
    return metrics, path


def analyse_plan(record: dict, result: dict | None = None, jobs: int = 1,
                 comparison: bool = True, mpc_runs: int = 0) -> Analysis | None:
    """
    Rebuild the plan's problem and (comparison) re-run the candidates and the baselines.

    None when the run produced no plan. Needs record['recovery_parameters'] (the node's
    parameters as read from its parameter service) and, for the comparison,
    record['mock_parameters'] (the conditions) and record['injected_faults'] (every injected
    fault; a single-fault record's fault_request). result (analysis.analyse_run) adds row (e),
    the recovery as flown; mpc_runs > 0 row (f), the NMPC.
    """
    from auv_fault_recovery.core.model import default_vehicle_config_path, load_vehicle_config

    chosen = recovery_plan(record)
    if chosen is None:
        return None
    _, wall, plan = chosen
    recovery = record['recovery_parameters']
    vehicle = load_vehicle_config(recovery.get('vehicle_config') or
                                  str(default_vehicle_config_path()))
    reports = [f for _, when, f in record.get('faults', []) if when <= wall and not f.is_healthy]
    if not reports:
        raise ValueError('no fault report preceded the plan')
    setup = plan_setup(plan, vehicle, reports[-1], recovery['velocity_weight'],
                       recovery['tolerance_m'])
    thetas = plan_thetas(plan, setup)
    clean = batched_rollout(setup, thetas)
    errors = np.linalg.norm(clean.final_state[:, :2] - np.array(setup.target), axis=1)
    near = float(recovery['near_m'])
    analysis = Analysis(plan=plan, setup=setup, thetas=thetas, near=near,
                        noiseless_errors=errors, seed=int(recovery['seed']),
                        conditions=RunConditions.from_record(record, vehicle.thruster_count))
    if not comparison:
        return analysis
    analysis.runs = recompute_candidates(
        setup, thetas, int(recovery['noise_runs']), float(recovery['noise_std']),
        int(recovery['seed']), float(plan['alpha']), recovery['covariance_metric'], near)
    analysis.deviation = table_deviation(plan['candidates'], analysis.runs.table)
    flown = None if result is None else flown_run(record, result, setup, near)
    notes = []
    if mpc_runs <= 0:
        notes.append('(f) NMPC: not flown (--mpc-runs N adds it; about 30 s of CPU per run '
                     'on this machine, measured)')
    arguments = (setup, thetas, int(plan['selected_rank']), float(record['goal'][2]),
                 int(recovery['noise_runs']), analysis.seed, near, analysis.conditions)
    analysis.rows, analysis.paths = compare(*arguments, jobs=jobs, flown=flown,
                                            mpc_runs=mpc_runs)
    if flown is None:
        notes.append('(e) the recovery as flown: no odometry of a finished recovery')
    if int(plan['selected_rank']) == 1:
        notes.append('(c) and (d) are the same policy: the covariance selection picked the '
                     'noiseless best (rank 1)')
    analysis.notes = tuple(notes)
    return analysis
