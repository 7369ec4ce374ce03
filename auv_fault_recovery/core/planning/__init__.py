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
The recovery computation: DE, refinement, seeding, eqs. (3)-(6), planner, portfolio.

The face of auv_fault_recovery.core.planning: its public names, each from the module named
beside it, imported on first use (core/_lazy.py).
"""

from auv_fault_recovery.core._lazy import lazy_face

__getattr__, __dir__, __all__ = lazy_face(__name__, {
    'search': ('SearchSettings', 'SearchProgress', 'SearchResult', 'differential_evolution'),
    'refine': ('RefinementSettings', 'RefinementResult', 'refine_candidates'),
    'seeding': ('reallocation_seed', 'feedback_seed'),
    'robustness': ('COVARIANCE_METRICS', 'ALPHA_SWEEP', 'CandidateScore', 'RobustnessTable',
                   'covariance_metric', 'score_candidates'),
    'planner': ('PlannerSettings', 'RecoveryPlan', 'RecoveryInfeasible', 'PortfolioOutcome',
                'check_feasible', 'distinct_candidates', 'plan_recovery',
                'planar_infeasibility'),
    'portfolio': ('portfolio', 'score_portfolio', 'fly_selection', 'tracking_spec'),
    'receding_horizon': ('PlanLibrary', 'continued_setup', 'on_refined_faults', 'plan_commands',
                         'predict_under_plan', 'remaining_horizon', 'shifted_warm_start',
                         'relative_goal'),
    'plan_library_file': ('PlanRecord', 'install_records', 'load_plan_library',
                          'save_plan_library', 'best_records'),
})
