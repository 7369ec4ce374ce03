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
The recovery computation: search, n distinct candidates, covariance analysis, the plan.

plan_recovery() is what the recovery node runs in its worker thread:
  1. validate the problem (the usable thrusters must be able to move the vehicle in the plane);
  2. island DE on the eq. (2) cost (search.py), one island per wanted candidate, its first
     population seeded with the re-allocation law flown in the model (seeding.py);
  3. the top n DISTINCT policies: island bests and then the rest of the final populations, in
     order of noiseless cost, each kept only if its noiseless (x, y) trajectory stays at least
     `min_separation_m` away, at some time, from every policy already kept (the maximum over
     time of the distance between the two paths), so that near-copies of one optimum are not
     counted twice. 0.1 m is above the spread of a converged island (0.04 to 0.1 m measured
     on the default scenario) and below the separation of most island optima (0.2 to 1 m);
     when fewer than n distinct policies exist, fewer are analysed (the table says so);
     then each is polished by Levenberg-Marquardt on the eq. (2) residuals (refine.py),
     which may merge two into one optimum (the copy is dropped);
  4. M noisy re-simulations of each (common random numbers: the same M noise sequences for
     every candidate, so their differences are the policies', not the draws') and the
     covariance scoring (robustness.py);
  5. the plan: the selected parameters, their setpoints u(t_k) and the predicted path.

One safeguard beyond the paper: a candidate whose noiseless run ends farther than `near_m`
from the target cannot be selected while another one gets there (all can, when none does).
Without it, a policy that reliably stops 1 m short has a small covariance and won the
selection on one seed of five in bench_recovery.py; the paper's top policies all reached.
A second one for vehicles that can tilt (issue #29): a candidate whose noiseless run rolls or
pitches beyond `max_tilt_deg` cannot be selected while another stays within it
(selectable_mask; the planar final error alone cannot tell a plan that rolled over).
"""

import dataclasses
from dataclasses import dataclass, field
import math
import threading
import time

from auv_fault_recovery.core.control import ReallocationFeedback, StrategyKind, StrategySpec
from auv_fault_recovery.core.planning.refine import refine_candidates
from auv_fault_recovery.core.planning.robustness import COVARIANCE_METRICS, RobustnessTable, \
    score_candidates
from auv_fault_recovery.core.planning.search import differential_evolution, Progress, \
    SearchSettings
from auv_fault_recovery.core.planning.seeding import reallocation_seed
from auv_fault_recovery.core.sim import batched_rollout, command_noise, horizontal_rank, \
    rollout_costs, RolloutSetup, tilt_and_depth_error, vertical_hold_limits
import numpy as np


class RecoveryInfeasible(ValueError):
    """The fault leaves no usable thrusters able to move the vehicle in the plane."""


@dataclass(frozen=True)
class PlannerSettings:
    """Settings of the whole recovery computation (search, candidates, robustness)."""

    search: SearchSettings = field(default_factory=SearchSettings)
    top_n: int = 5                      # candidates analysed (paper: 5)
    min_separation_m: float = 0.1       # distinctness of candidate trajectories, see below
    noise_runs: int = 30                # M noisy runs per candidate (paper: 30)
    # Sigma of the command noise of the robustness runs, command units. The paper does not
    # state it. 0.05 (5 % of full scale, 10 % of the sway range) is above the mock vehicle's
    # 0.02 on purpose: the runs stand in for every error the onboard model does not have
    # (mismatch, currents, the start-state prediction), not only for the measured noise.
    noise_std: float = 0.05
    noise_seed: int = 0
    alpha: float = 0.5                  # eq. (6)
    covariance_metric: str = 'product'  # eq. (4)
    near_m: float = 0.2                 # second success radius of the table
    # One thread: a generation is only ~80 rollouts, and splitting it costs more than it gains
    # (bench_recovery.py, 5 seeds, 2 cores: p50 0.75 s on 1 thread, 1.35 s on 2).
    threads: int = 1
    record_noisy_paths: bool = False
    # Beyond the paper (issue #11): DE explores, Levenberg-Marquardt on the eq. (2) residuals
    # converges (core/planning/refine.py). With a wall-clock deadline the search stops at
    # (1 - refine_share) of it and the refinement takes the rest; without one (simulated
    # flights), the refinement runs its iteration budget. 0.5: at the node's 0.8 s deadline
    # the DE's half still finds the basin and LM converges in it; a smaller share left DE too
    # little time (cold first plans of bench_plan_library.py; the figures are in
    # doc/results.md, 16 December).
    refine: bool = True
    refine_share: float = 0.5
    # Seed the search with the re-allocation feedback law flown in the model, projected on
    # the Fourier basis (core/planning/seeding.py).
    feedback_seed: bool = True
    # Largest |roll| or |pitch| of a selectable candidate's noiseless run, deg (180: no
    # limit). Ours: the BlueROV2 Heavy's plans tilt up to 16 deg with its attitude hold
    # (doc/results.md, 21 December 2026), a vehicle that rolls past 25 deg has left the
    # attitude its sensors (a DVL's beams, a camera) were mounted for. The Girona 500's
    # metacentric height keeps its plans within a degree: the limit never binds there.
    max_tilt_deg: float = 25.0

    def __post_init__(self) -> None:
        """Validate; raise ValueError naming the bad setting."""
        if int(self.top_n) != self.top_n or self.top_n < 1:
            raise ValueError(f'top_n must be an integer >= 1, got {self.top_n!r}')
        if not (self.min_separation_m >= 0.0):
            raise ValueError(f'min_separation_m must be >= 0, got {self.min_separation_m!r}')
        if int(self.noise_runs) != self.noise_runs or self.noise_runs < 2:
            raise ValueError(f'noise_runs must be an integer >= 2, got {self.noise_runs!r}')
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0.0):
            raise ValueError(f'noise_std must be >= 0, got {self.noise_std!r}')
        if not (0.0 <= self.alpha <= 1.0):
            raise ValueError(f'alpha must be in [0, 1], got {self.alpha!r}')
        if self.covariance_metric not in COVARIANCE_METRICS:
            raise ValueError(f'covariance_metric must be one of {COVARIANCE_METRICS}, got '
                             f'{self.covariance_metric!r}')
        if not (self.near_m > 0.0):
            raise ValueError(f'near_m must be > 0, got {self.near_m!r}')
        if int(self.threads) != self.threads or self.threads < 1:
            raise ValueError(f'threads must be an integer >= 1, got {self.threads!r}')
        if not (0.0 <= self.refine_share < 1.0):
            raise ValueError(f'refine_share must be in [0, 1), got {self.refine_share!r}')
        if not (0.0 < self.max_tilt_deg <= 180.0):
            raise ValueError(f'max_tilt_deg must be in (0, 180], got {self.max_tilt_deg!r}')


@dataclass(frozen=True)
class PortfolioOutcome:
    """Every candidate strategy of one recovery computation, scored in one table."""

    labels: tuple                       # 'policy 1', ..., 'reallocation', 'tracking 1', ...
    kinds: tuple                        # StrategyKind, per candidate
    policy_ranks: tuple                 # the DE policy a candidate flies or tracks; 0 none
    table: RobustnessTable
    predicted_states: np.ndarray        # (C, K + 1, size) noiseless
    setpoints: np.ndarray               # (C, K, n) noiseless applied commands
    specs: tuple                        # FeedbackSpec (one plan) per candidate, None open loop

    def as_rows(self) -> list:
        """Return one dict per candidate: label, kind and the table's columns."""
        return [{'label': label, 'kind': kind, **row.as_row()}
                for label, kind, row in zip(self.labels, self.kinds, self.table.candidates)]


@dataclass(frozen=True)
class RecoveryPlan:
    """The result of plan_recovery(): what to command and why."""

    setup: RolloutSetup                  # the problem it solves (start, target, faults, ...)
    theta: np.ndarray                    # selected parameters, (P,)
    setpoints: np.ndarray                # (K, n) noiseless applied commands u(t_k)
    predicted_states: np.ndarray         # (K + 1, state size) noiseless prediction
    candidate_thetas: np.ndarray         # (n, P) in noiseless rank order
    candidate_paths: np.ndarray          # (n, K + 1, 2) noiseless (x, y) paths
    table: RobustnessTable
    generations: int
    evaluations: int
    stop_reason: str
    timings: dict                        # search_s, noisy_s, selection_s, total_s
    noisy_paths: np.ndarray | None = None  # (n, M, K + 1, 2) when recorded
    # (n,) each candidate's noiseless max |roll| or |pitch| (deg) and max |z - z_start| (m).
    candidate_tilt_deg: np.ndarray | None = None
    candidate_depth_error_m: np.ndarray | None = None
    # What flies: open loop (theta), or a feedback law (core/planning/portfolio.py chose it).
    strategy: StrategyKind = StrategyKind.OPEN_LOOP
    feedback: StrategySpec | None = None     # the spec of a feedback strategy's law
    portfolio: PortfolioOutcome | None = None    # when one was scored
    strategy_label: str = ''             # the portfolio's label of what flies

    @property
    def selected_rank(self) -> int:
        """Return the 1-based noiseless rank of the selected policy."""
        return self.table.selected_candidate.rank

    @property
    def predicted_final_error(self) -> float:
        """Return the noiseless distance to the target at T, m."""
        return float(np.linalg.norm(self.predicted_states[-1, :2] - np.array(self.setup.target)))

    @property
    def predicted_attitude(self) -> tuple:
        """Return (max tilt, deg; max depth error, m) of what flies, noiseless prediction."""
        tilt, depth = tilt_and_depth_error(self.predicted_states, self.setup.start[2])
        return float(tilt), float(depth)

    def driven_commands(self, t: float) -> np.ndarray:
        """Return the policy's commands for the driven thrusters at plan time t (clipped)."""
        return self.setup.driven_commands(self.theta, np.array([t]))[0]

    def summary(self) -> dict:
        """Return a JSON-friendly summary: selection, tables, timings."""
        tilt, depth_error = self.predicted_attitude
        summary = {
            'strategy': self.strategy,
            'strategy_label': self.strategy_label or f'policy {self.selected_rank}',
            'selected_rank': self.selected_rank,
            'alpha': self.table.alpha,
            'driven_thrusters': [self.setup.vehicle.thruster_names[j] for j in self.setup.driven],
            'theta': self.theta.tolist(),
            'candidate_thetas': self.candidate_thetas.tolist(),
            'predicted_final_error_m': self.predicted_final_error,
            'predicted_max_tilt_deg': tilt,
            'predicted_max_depth_error_m': depth_error,
            'vertical_hold': vertical_hold_limits(self.setup.vehicle, self.setup.faults) or
            'depth held' + (', level' if self.setup.vehicle.attitude_hold.active else ''),
            'candidates': [c.as_row() for c in self.table.candidates],
            'alpha_sweep': [{'alpha': a, 'selected_rank': r} for a, r in self.table.alpha_sweep],
            'generations': self.generations,
            'evaluations': self.evaluations,
            'stop_reason': self.stop_reason,
            'timings': dict(self.timings),
        }
        if self.portfolio is not None:
            summary['portfolio'] = self.portfolio.as_rows()
            summary['portfolio_selected'] = self.portfolio.labels[self.portfolio.table.selected]
            summary['portfolio_alpha_sweep'] = [
                {'alpha': a, 'selected': self.portfolio.labels[r - 1]}
                for a, r in self.portfolio.table.alpha_sweep]
        return summary


def check_feasible(setup: RolloutSetup) -> None:
    """
    Raise RecoveryInfeasible unless the driven thrusters can move the vehicle in the plane.

    Criterion: the (X, Y, N) rows of B over the driven thrusters have rank >= 2 — a force and
    an independent yaw moment (or two forces), so the vehicle can both push and turn toward
    any point of the plane. One surge thruster with the sway thruster qualifies (the paper's
    case); one thruster alone does not: its force and moment come in a fixed ratio, like a car
    with its steering locked, which retraces the same circle forward and backward.
    """
    reason = planar_infeasibility(setup.vehicle, setup.driven)
    if reason is not None:
        raise RecoveryInfeasible(reason)


PLANAR_NAMES = ('surge', 'sway', 'yaw')


def planar_infeasibility(vehicle, thrusters) -> str | None:
    """
    Return why these thrusters cannot steer the vehicle to a point, naming what is lost.

    None when they can (check_feasible's criterion). A direction is lost when no combination
    of the thrusters pushes along it alone: one thruster left pushes only in a fixed mix of
    surge, sway and yaw, so all three are lost as independent directions.
    """
    thrusters = list(thrusters)
    if not thrusters:
        return 'no usable horizontal thruster is left: lost directions surge, sway, yaw'
    rank = horizontal_rank(vehicle, thrusters)
    if rank >= 2:
        return None
    planar = vehicle.thruster_allocation[[0, 1, 5]][:, thrusters]
    lost = [name for axis, name in enumerate(PLANAR_NAMES)
            if np.linalg.matrix_rank(np.column_stack([planar, np.eye(3)[axis]]),
                                     tol=1e-9) > rank]
    names = [vehicle.thruster_names[j] for j in thrusters]
    return (f'the usable thrusters {names} span only {rank} of the planar directions (surge, '
            f'sway, yaw): lost directions {", ".join(lost)}; the vehicle cannot be steered to '
            f'a point in the plane')


def selectable_mask(noiseless_errors: np.ndarray, tilt_deg: np.ndarray, near: float,
                    max_tilt_deg: float) -> np.ndarray:
    """
    Return which candidates may be selected: within max_tilt_deg, and reaching within near.

    Level first: among the level candidates, those that reach (all level ones when none
    reaches); when none is level, those that reach, as without the limit. All False means
    "no rule applies" (robustness.select then takes every candidate).
    """
    reaches = np.asarray(noiseless_errors) <= near
    level = np.asarray(tilt_deg) <= max_tilt_deg
    if not np.any(level):
        return reaches
    both = reaches & level
    return both if np.any(both) else level


def distinct_candidates(paths: np.ndarray, costs: np.ndarray, count: int,
                        min_separation: float) -> list:
    """
    Return up to `count` indices, by increasing cost, of mutually distinct trajectories.

    Two trajectories are distinct when the largest distance between them over time is at least
    `min_separation`. paths: (N, K + 1, 2).
    """
    chosen = []
    for index in np.argsort(costs, kind='stable'):
        if not np.isfinite(costs[index]):
            continue
        if all(np.max(np.linalg.norm(paths[index] - paths[j], axis=1)) >= min_separation
               for j in chosen):
            chosen.append(int(index))
            if len(chosen) == count:
                break
    return chosen


def plan_recovery(setup: RolloutSetup, settings: PlannerSettings = PlannerSettings(),
                  cancel: threading.Event | None = None, progress: Progress | None = None,
                  initial: np.ndarray | None = None) -> RecoveryPlan:
    """
    Run the whole recovery computation; see the module docstring.

    cancel: set it from another thread to stop the search within one generation (the best so
    far is still analysed and returned; stop_reason says 'cancelled'). initial: optional
    warm-start parameter vectors (M, P).
    """
    started = time.perf_counter()
    check_feasible(setup)
    search_settings = settings.search
    if search_settings.islands < settings.top_n:
        search_settings = dataclasses.replace(search_settings, islands=settings.top_n)
    deadline = search_settings.deadline_s
    if settings.refine and math.isfinite(deadline):
        search_settings = dataclasses.replace(
            search_settings, deadline_s=deadline * (1.0 - settings.refine_share))
    if settings.feedback_seed:
        law = ReallocationFeedback(setup.vehicle, setup.faults,
                                   (*setup.target, setup.start[2]), setup.start[2])
        seed = reallocation_seed(setup, law)[None]
        initial = seed if initial is None or len(initial) == 0 else \
            np.concatenate([np.atleast_2d(initial), seed])
    result = differential_evolution(
        lambda thetas: rollout_costs(setup, thetas, settings.threads),
        setup.parameter_bounds(), search_settings, initial=initial, cancel=cancel,
        progress=progress)

    # Pool: island bests first, then every final member; one recorded noiseless batch.
    pool = np.concatenate([result.island_best_x,
                           result.population.reshape(-1, result.population.shape[-1])])
    pool_costs = np.concatenate([result.island_best_cost, result.costs.ravel()])
    recorded = batched_rollout(setup, pool, record=True)
    paths = recorded.states[:, :, :2]
    chosen = distinct_candidates(paths, pool_costs, settings.top_n, settings.min_separation_m)
    thetas, costs = pool[chosen], pool_costs[chosen]
    evaluations = result.evaluations
    if settings.refine:
        left = deadline - (time.perf_counter() - started)
        refined = refine_candidates(setup, thetas, max(left, 1e-3), cancel=cancel,
                                    min_separation_m=settings.min_separation_m)
        order = np.argsort(refined.costs, kind='stable')
        thetas, costs = refined.thetas[order], refined.costs[order]
        evaluations += refined.evaluations
    candidates = batched_rollout(setup, thetas, record=True)
    searched = time.perf_counter()

    runs = settings.noise_runs
    noise = command_noise(setup, runs, settings.noise_std, settings.noise_seed)
    repeated = np.repeat(thetas, runs, axis=0)
    noisy = batched_rollout(setup, repeated, np.tile(noise, (len(thetas), 1, 1)),
                            record=settings.record_noisy_paths)
    noisy_done = time.perf_counter()

    finals = noisy.final_state[:, :2].reshape(len(thetas), runs, 2)
    noiseless_errors = np.linalg.norm(
        candidates.final_state[:, :2] - np.array(setup.target), axis=1)
    tilt, depth_error = tilt_and_depth_error(candidates.states, setup.start[2])
    table = score_candidates(finals, noisy.time_to_target.reshape(len(thetas), runs),
                             np.array(setup.target), setup.horizon, setup.tolerance,
                             settings.alpha, costs=costs,
                             metric=settings.covariance_metric, near=settings.near_m,
                             eligible=selectable_mask(noiseless_errors, tilt, settings.near_m,
                                                      settings.max_tilt_deg))
    selected = table.selected
    finished = time.perf_counter()
    noisy_paths = None
    if settings.record_noisy_paths:
        noisy_paths = noisy.states[:, :, :2].reshape(len(thetas), runs, -1, 2)
    return RecoveryPlan(
        setup=setup, theta=thetas[selected].copy(), setpoints=candidates.commands[selected],
        predicted_states=candidates.states[selected], candidate_thetas=thetas,
        candidate_paths=candidates.states[:, :, :2], table=table,
        generations=result.generations, evaluations=evaluations,
        stop_reason=result.stop_reason,
        timings={'search_s': searched - started, 'noisy_s': noisy_done - searched,
                 'selection_s': finished - noisy_done, 'total_s': finished - started},
        noisy_paths=noisy_paths, candidate_tilt_deg=tilt, candidate_depth_error_m=depth_error)
