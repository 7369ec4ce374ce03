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
A portfolio of recovery strategies, rated by one robustness analysis (the paper's, widened).

No single strategy holds across the fault space: the DE plan flown open loop fails where a
faulty thruster stays usable (24 parameters, DE stalls) or where the water differs from the
model, the re-allocation controller where the planar allocation is rank-deficient and the
start is at rest. The paper's idea is the arbiter: rate each candidate by its behaviour in
noisy simulation and fly the most robust. The candidates here are
  - 'policy k': the n distinct DE optima, open loop (the paper's candidates, planner.py);
  - 'reallocation': the go-to-point feedback law over the controllable thrusters
    (feedback.ReallocationFeedback);
  - 'tracking k': policy k's predicted trajectory tracked by feedback, its commands as feed-
    forward (feedback.TrackingFeedback), so open-loop drift is corrected every step;
  - 'mpc' (only when asked for: parameter portfolio_mpc, or strategy mpc): the NMPC peer
    (core/control/mpc.py, its mission formulation to the plan's end T), rated by its proxy
    (mpc_flights.mpc_noisy_rollouts: 0.5 to 1 s of CPU, which does not fit the default 1 s
    budget beside the search, hence off by default). The proxy rates the NMPC's first window
    and then the re-allocation law, so it misjudges the NMPC where the goal lies beyond that
    window or the vehicle cannot stop (doc/results.md, 21 December 2026).
Every candidate is flown through the SAME M noisy runs (common random numbers: the same
command noise sequences) and scored by the same eqs. (3)-(6) in one table. The selection
rule adds two safeguards to the paper's alpha-weighted score, both measured on the scenario
matrix (bench/bench_scenarios.py): a candidate must reach the target in the noiseless model
(within near_m, planner.py's rule), and its share of noisy runs within near_m must be within
SHARE_MARGIN of the best candidate's: the covariance of a strategy that reliably stops short
is small, and min-max normalisation over strategies as different as an open-loop policy and
a feedback law would otherwise let it win.
"""

import dataclasses

from auv_fault_recovery.core.control import batched_feedback_rollout, FeedbackGains, \
    FeedbackSpec, mpc_noisy_rollouts, MpcSpec, reference_flight, StrategyKind, TrackingFeedback
from auv_fault_recovery.core.model import UncertaintyModel
from auv_fault_recovery.core.planning.planner import PortfolioOutcome, RecoveryPlan, \
    selectable_mask
from auv_fault_recovery.core.planning.robustness import score_candidates
from auv_fault_recovery.core.sim import batched_rollout, command_noise, RolloutSetup, \
    tilt_and_depth_error
import numpy as np

KINDS = (StrategyKind.OPEN_LOOP, StrategyKind.REALLOCATION, StrategyKind.TRACKING)
"""The strategy kinds the portfolio scores by default (the NMPC only with portfolio_mpc)."""
ALL_KINDS = KINDS + (StrategyKind.MPC,)
SHARE_MARGIN = 0.1     # a selectable candidate's success share is within this of the best


def tracking_spec(plan_states: np.ndarray, plan_setpoints: np.ndarray, setup: RolloutSetup,
                  goal_z: float, gains: FeedbackGains | None = None) -> FeedbackSpec:
    """Return the tracking strategy of one plan (its predicted states and commands)."""
    return FeedbackSpec(StrategyKind.TRACKING, (*setup.target, goal_z), setup.start[2],
                        gains or FeedbackGains(),
                        reference_states=np.asarray(plan_states)[None],
                        feedforward=np.asarray(plan_setpoints)[None], dt=setup.dt)


def selectable(noiseless_errors: np.ndarray, shares: np.ndarray, near: float,
               tilt_deg: np.ndarray | None = None, max_tilt_deg: float = 180.0) -> np.ndarray:
    """
    Return the selection mask: level and reaching noiselessly, and near the best noisy share.

    Level and reaching as planner.selectable_mask decides (level first); tilt_deg None: every
    candidate counts as level.
    """
    tilt = np.zeros(len(noiseless_errors)) if tilt_deg is None else np.asarray(tilt_deg)
    pool = selectable_mask(noiseless_errors, tilt, near, max_tilt_deg)
    pool = pool if np.any(pool) else np.ones_like(pool)
    best = float(np.max(np.where(pool, shares, -np.inf)))
    return pool & (shares >= best - SHARE_MARGIN)


def score_portfolio(plan: RecoveryPlan, noise_runs: int, noise_std: float, noise_seed: int,
                    alpha: float, metric: str, near: float, kinds: tuple = KINDS,
                    uncertainty: UncertaintyModel | None = None,
                    gains: FeedbackGains | None = None,
                    max_tilt_deg: float = 180.0) -> PortfolioOutcome:
    """
    Rate the DE plan's candidates and the feedback strategies on the same noisy runs.

    The open-loop candidates are plan.candidate_thetas (noiseless rank order); tracking is
    built on each of them; re-allocation once. uncertainty: each noisy run also draws a model
    (damping, thrust, added-mass factors and a current around the setup's), the same draws
    for every candidate, so that the covariance measures robustness to what the onboard
    model gets wrong, not only to command noise. gains: of the feedback laws (their defaults
    when None). max_tilt_deg: a candidate predicted to tilt more is not selectable while
    another is not (PlannerSettings.max_tilt_deg; 180 deg, no limit, by default here).
    """
    gains = gains or FeedbackGains()
    setup = plan.setup
    goal_z = setup.start[2]
    runs = noise_runs
    noise = command_noise(setup, runs, noise_std, noise_seed)
    draws = None if uncertainty is None or uncertainty.is_nominal else \
        uncertainty.sample(runs, noise_seed)
    thetas = plan.candidate_thetas
    count = len(thetas)
    labels, kind_of, ranks, specs = [], [], [], []
    states, commands, finals, times, costs = [], [], [], [], []

    def add(entries: list, clean, noisy) -> None:
        """Append candidates (label, kind, policy rank, spec) with their runs, in order."""
        for label, kind, rank, spec in entries:
            labels.append(label)
            kind_of.append(kind)
            ranks.append(rank)
            specs.append(spec)
        states.append(clean.states)
        commands.append(clean.commands)
        finals.append(noisy.final_state[:, :2].reshape(len(entries), runs, 2))
        times.append(noisy.time_to_target.reshape(len(entries), runs))
        costs.append(clean.cost)

    recorded = batched_rollout(setup, thetas, record=True)
    if StrategyKind.OPEN_LOOP in kinds:
        noisy = batched_rollout(setup, np.repeat(thetas, runs, axis=0),
                                np.tile(noise, (count, 1, 1)),
                                perturbation=None if draws is None else draws.tile(count))
        add([(f'policy {p + 1}', StrategyKind.OPEN_LOOP, p + 1, None) for p in range(count)],
            recorded, noisy)
    if StrategyKind.REALLOCATION in kinds:
        spec = FeedbackSpec(StrategyKind.REALLOCATION, (*setup.target, goal_z), goal_z, gains)
        clean = batched_feedback_rollout(setup, spec, record=True)
        noisy = batched_feedback_rollout(setup, spec, noise, perturbation=draws)
        add([('reallocation', StrategyKind.REALLOCATION, 0, spec)], clean, noisy)
    if StrategyKind.TRACKING in kinds:
        batch = FeedbackSpec(StrategyKind.TRACKING, (*setup.target, goal_z), goal_z, gains,
                             reference_states=recorded.states, feedforward=recorded.commands,
                             dt=setup.dt)
        clean = batched_feedback_rollout(setup, batch, record=True)
        repeated = FeedbackSpec(StrategyKind.TRACKING, (*setup.target, goal_z), goal_z, gains,
                                reference_states=np.repeat(recorded.states, runs, axis=0),
                                feedforward=np.repeat(recorded.commands, runs, axis=0),
                                dt=setup.dt)
        noisy = batched_feedback_rollout(
            setup, repeated, np.tile(noise, (count, 1, 1)),
            perturbation=None if draws is None else draws.tile(count))
        add([(f'tracking {p + 1}', StrategyKind.TRACKING, p + 1,
              tracking_spec(recorded.states[p], recorded.commands[p], setup, goal_z, gains))
             for p in range(count)], clean, noisy)
    if StrategyKind.MPC in kinds:
        # Its own closed-loop noisy runs do not fit the budget (seconds of CPU a run): the
        # proxy of mpc.mpc_noisy_rollouts, its first solve's prediction tracked by feedback.
        # What flies is the NMPC itself, with the mission end T.
        spec = MpcSpec((*setup.target, goal_z), goal_z, tuple(setup.current),
                       mission_end_s=setup.horizon)
        controller = spec.controller(setup.vehicle, setup.faults)
        noisy = mpc_noisy_rollouts(controller, setup, noise, perturbation=draws, gains=gains)
        reference, feedforward = reference_flight(controller, np.array(setup.start), setup.dt,
                                                  setup.current, setup.horizon)
        clean = batched_feedback_rollout(setup, TrackingFeedback(
            setup.vehicle, setup.faults, reference, feedforward, setup.dt,
            tuple(controller.goal), goal_z, gains), record=True)
        add([('mpc', StrategyKind.MPC, 0, spec)], clean, noisy)
    if not labels:
        raise ValueError(f'kinds must name at least one of {[str(k) for k in ALL_KINDS]}, got '
                         f'{kinds!r}')
    predicted = np.concatenate(states)
    final_positions = np.concatenate(finals)
    target = np.array(setup.target)
    noiseless_errors = np.linalg.norm(predicted[:, -1, :2] - target, axis=1)
    shares = np.mean(np.linalg.norm(final_positions - target, axis=2) <= near, axis=1)
    tilt, _ = tilt_and_depth_error(predicted, setup.start[2])
    table = score_candidates(final_positions, np.concatenate(times), target, setup.horizon,
                             setup.tolerance, alpha, costs=np.concatenate(costs),
                             metric=metric, near=near,
                             eligible=selectable(noiseless_errors, shares, near, tilt,
                                                 max_tilt_deg))
    return PortfolioOutcome(labels=tuple(labels), kinds=tuple(kind_of),
                            policy_ranks=tuple(ranks), table=table, predicted_states=predicted,
                            setpoints=np.concatenate(commands), specs=tuple(specs))


def fly_selection(plan: RecoveryPlan, outcome: PortfolioOutcome,
                  index: int | None = None) -> RecoveryPlan:
    """
    Return the plan that flies the portfolio's selected candidate (or candidate `index`).

    theta stays the DE policy behind it (the paper's selection for re-allocation), which is
    what a replan warm-starts from; predicted_states and setpoints become the candidate's.
    """
    index = outcome.table.selected if index is None else index
    rank = outcome.policy_ranks[index]
    theta = plan.candidate_thetas[rank - 1] if rank > 0 else plan.theta
    return dataclasses.replace(
        plan, theta=np.array(theta), setpoints=outcome.setpoints[index],
        predicted_states=outcome.predicted_states[index], strategy=outcome.kinds[index],
        feedback=outcome.specs[index], portfolio=outcome,
        strategy_label=outcome.labels[index])
