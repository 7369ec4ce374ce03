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
The executive's settings, from one checked set of parameter values, and what they choose to fly.

ExecutiveSettings.from_values turns the recovery node's parameters (recovery_parameters) into
the planner's, the rollouts' and the lifecycle's settings; choose_strategy applies the
`strategy` parameter to a computed plan (the paper's selection, top-1, the portfolio).

Strategy `paper` is the paper's pipeline (Jamali et al. 2014, section III) whatever the
parameters of the package's extensions say (PAPER_PIPELINE): DE alone from random
populations, the top n distinct open-loop policies, M noisy runs and eqs. (3)-(6), one
open-loop plan. `paper_refined` makes the same covariance selection over the candidates the
package plans by default (Levenberg-Marquardt refinement, the feedback seed, warm starts),
with the replan parameters as set: those merge the DE candidates (1.12 distinct ones on
average over 8 surge_port-dead scenarios, issue #28), which leaves the selection little to
choose from.
"""

import dataclasses
from dataclasses import dataclass
import importlib.util
from typing import Callable

from auv_fault_recovery.core.control import FeedbackGains, PlanarAllocation, StrategyKind
from auv_fault_recovery.core.model import FaultState, UncertaintyModel, VehicleConfig
from auv_fault_recovery.core.planning import fly_selection, PlannerSettings, portfolio, \
    RecoveryPlan, score_portfolio, SearchSettings
from auv_fault_recovery.core.recovery.recovery_parameters import default_values, \
    InfeasibleAction, StrategyChoice
from auv_fault_recovery.core.sim import batched_rollout

# Strategies that fly no open-loop candidate of the DE plan (portfolio: re-allocation feedback,
# the NMPC peer): their plan request runs a token search (one generation, no refinement, no
# feedback seed), which keeps the plan's setup, table and checks; a campaign's re-allocation
# flight spent 3.7 s of CPU on a search it threw away.
SEARCH_FREE_STRATEGIES = (StrategyChoice.REALLOCATION, StrategyChoice.MPC)
# What strategy `paper` sets over the parameter values: no refinement, no feedback seed, no
# warm start (from the plan library or the running plan), no replan, no tilt limit (the
# paper's model is planar).
PAPER_PIPELINE = {'refine': False, 'feedback_seed': False, 'warm_start': False,
                  'replan_period_s': 0.0, 'replan_deviation_m': 0.0, 'replan_end_error_m': 0.0,
                  'max_tilt_deg': 180.0}
# Strategies that fly the covariance-selected open-loop policy of the plan as planned.
COVARIANCE_PICKS = (StrategyChoice.PAPER, StrategyChoice.PAPER_REFINED)

Planner = Callable[..., RecoveryPlan]
"""plan(setup, settings, cancel=, progress=, initial=) -> plan; planner.plan_recovery's form."""


def nmpc_installed() -> bool:
    """
    Return whether CasADi, which the NMPC peer needs, can be imported here.

    Asked anew each time (once per plan request and parameter change; find_spec answers from
    sys.modules once CasADi is loaded), so that a test can take CasADi away.
    """
    return importlib.util.find_spec('casadi') is not None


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
    strategy: StrategyChoice
    uncertainty: UncertaintyModel = UncertaintyModel()
    portfolio_mpc: bool = False
    mpc_unholdable: bool = False
    infeasible_action: InfeasibleAction = InfeasibleAction.SURFACE
    surface_rate_mps: float = 0.1

    @property
    def searches_policies(self) -> bool:
        """Return False for a strategy that flies no DE policy (SEARCH_FREE_STRATEGIES)."""
        return self.strategy not in SEARCH_FREE_STRATEGIES

    @classmethod
    def from_values(cls, values: dict | None = None) -> 'ExecutiveSettings':
        """
        Return the settings of a parameter set (recovery_parameters.PARAMETERS names).

        Strategy `paper` overrides the values of PAPER_PIPELINE (the module docstring).
        """
        v = {**default_values(), **(values or {})}
        if v['strategy'] == StrategyChoice.PAPER:
            v.update(PAPER_PIPELINE)
        search = SearchSettings(
            population_factor=v['population_factor'], islands=v['n_top'],
            mutation=(v['mutation_min'], v['mutation_max']), crossover=v['crossover'],
            max_generations=v['max_generations'], deadline_s=v['deadline_s'], seed=v['seed'])
        planner = PlannerSettings(
            search=search, top_n=v['n_top'], min_separation_m=v['min_separation_m'],
            noise_runs=v['noise_runs'], noise_std=v['noise_std'], noise_seed=v['seed'],
            alpha=v['alpha'], covariance_metric=v['covariance_metric'], near_m=v['near_m'],
            threads=v['threads'], refine=bool(v['refine']),
            feedback_seed=bool(v['feedback_seed']), max_tilt_deg=v['max_tilt_deg'])
        setup_args = (('horizon', v['horizon_s']), ('dt', v['dt_s']),
                      ('velocity_weight', v['velocity_weight']),
                      ('tolerance', v['tolerance_m']), ('basis_order', v['fourier_order']))
        return cls(planner=planner, setup_args=setup_args, deadline_s=v['deadline_s'],
                   start_margin_s=v['start_margin_s'], replan_period_s=v['replan_period_s'],
                   replan_deviation_m=v['replan_deviation_m'],
                   replan_end_error_m=v['replan_end_error_m'],
                   min_replan_horizon_s=v['min_replan_horizon_s'],
                   warm_start=bool(v['warm_start']),
                   strategy=StrategyChoice(v['strategy']),
                   uncertainty=UncertaintyModel(
                       damping_std=v['uncertainty_damping_std'],
                       thrust_std=v['uncertainty_thrust_std'],
                       added_mass_std=v['uncertainty_added_mass_std'],
                       current_std=v['uncertainty_current_std']),
                   portfolio_mpc=bool(v['portfolio_mpc']),
                   mpc_unholdable=bool(v['mpc_unholdable']),
                   infeasible_action=InfeasibleAction(v['infeasible_action']),
                   surface_rate_mps=float(v['surface_rate_mps']))

    def for_faults(self, vehicle: VehicleConfig, faults: FaultState) -> 'ExecutiveSettings':
        """
        Return the settings a plan for this fault set runs with.

        Under strategy auto with mpc_unholdable, a fault set whose thrusters cannot hold
        position (PlanarAllocation.holds_position: a stuck force nothing opposes) flies the
        NMPC peer, planned to the mission end, when CasADi is there: the vehicle cannot stop,
        so what counts is where it is at T, which the NMPC re-solves for from every state
        while the portfolio's plans fly one prediction (the stuck-sway cell, doc/results.md).
        """
        if self.strategy != StrategyChoice.AUTO or not self.mpc_unholdable or \
                not nmpc_installed():
            return self
        if PlanarAllocation(vehicle, faults, FeedbackGains().rcond).holds_position:
            return self
        return dataclasses.replace(self, strategy=StrategyChoice.MPC)

    @property
    def dt(self) -> float:
        """Return the planning step, s."""
        return dict(self.setup_args)['dt']


def choose_strategy(plan: RecoveryPlan, settings: ExecutiveSettings) -> RecoveryPlan:
    """
    Return what flies, by the strategy setting, from the DE plan (paper's selection).

    paper, paper_refined: the covariance-selected policy, open loop; top1: the noiselessly
    best policy; auto: the robustness selection over the whole portfolio
    (core/planning/portfolio.py); reallocation, tracking: the best of that kind by the same
    table.
    """
    if settings.strategy in (*COVARIANCE_PICKS, StrategyChoice.TOP1):
        flown = plan if settings.strategy in COVARIANCE_PICKS else select_top1(plan)
        return dataclasses.replace(flown, strategy_label=f'policy {flown.selected_rank}')
    if settings.strategy == StrategyChoice.AUTO:
        kinds = portfolio.ALL_KINDS if settings.portfolio_mpc else portfolio.KINDS
    else:
        kinds = (StrategyKind(settings.strategy),)
    chosen = settings.planner
    outcome = score_portfolio(plan, chosen.noise_runs, chosen.noise_std, chosen.noise_seed,
                              chosen.alpha, chosen.covariance_metric, chosen.near_m, kinds,
                              settings.uncertainty, max_tilt_deg=chosen.max_tilt_deg)
    return fly_selection(plan, outcome)


def select_top1(plan: RecoveryPlan) -> RecoveryPlan:
    """Return the plan with the noiselessly best candidate (rank 1) flown instead."""
    if plan.selected_rank == 1:
        return plan
    recorded = batched_rollout(plan.setup, plan.candidate_thetas[:1], record=True)
    table = dataclasses.replace(plan.table, selected=0)
    return dataclasses.replace(plan, theta=plan.candidate_thetas[0].copy(),
                               setpoints=recorded.commands[0],
                               predicted_states=recorded.states[0], table=table)
