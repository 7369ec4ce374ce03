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
The recovery's parameters as data: defaults, descriptions, ranges, and their consistency rule.

recovery_node declares exactly these (ParameterDescriptor from each entry), the benchmarks
and the campaign runner take overrides by the same names, and executive_settings.ExecutiveSettings
turns one full set of values into the ROS-free settings of the recovery executive. Keeping the
table here, not in the node, is what lets a simulated flight run the node's own configuration.
"""

from enum import StrEnum
import math
from typing import Any

from auv_fault_recovery.core.planning import COVARIANCE_METRICS


class StrategyChoice(StrEnum):
    """The `strategy` parameter: the robustness selection over the portfolio, or one forced."""

    AUTO = 'auto'                   # the portfolio: every strategy kind, the most robust flies
    PAPER = 'paper'                 # the paper's pipeline: DE alone, covariance pick, one plan
    PAPER_REFINED = 'paper_refined'  # the covariance pick of the refined, seeded candidates
    TOP1 = 'top1'                   # the noiselessly best policy, open loop
    REALLOCATION = 'reallocation'   # the re-allocation feedback law
    TRACKING = 'tracking'           # the best policy tracked by feedback
    MPC = 'mpc'                     # the NMPC peer


STRATEGIES = tuple(str(choice) for choice in StrategyChoice)


class InfeasibleAction(StrEnum):
    """The `infeasible_action` parameter: what the vehicle does when it cannot be steered."""

    SURFACE = 'surface'             # the vertical thrusters left take it up at surface_rate_mps
    HOLD_DEPTH = 'hold_depth'       # they hold the depth it had when the recovery gave up
    STOP = 'stop'                   # zero thrust on every thruster (before issue #30)


INFEASIBLE_ACTIONS = tuple(str(action) for action in InfeasibleAction)

# name: (default, description, (low, high) or None, read_only)
PARAMETERS: dict[str, tuple] = {
    'vehicle_config': ('', 'Vehicle model YAML; empty = the bundled Girona 500 '
                       '(config/girona500.yaml).', None, True),
    'alpha': (0.5, 'Eq. (6) weight of the reward R against the covariance C.', (0.0, 1.0),
              False),
    'n_top': (5, 'Distinct candidate policies analysed (paper: 5).', (1, 20), False),
    'noise_runs': (30, 'Noisy re-simulations per candidate (paper: 30).', (2, 1000), False),
    'noise_std': (0.05, 'Gaussian command noise sigma of the robustness runs, command units.',
                  (0.0, 1.0), False),
    'tolerance_m': (0.02, 'Epsilon around the target for the time to target (paper: 2 cm).',
                    (0.001, 5.0), False),
    'near_m': (0.2, 'Second success radius of the candidate table; only candidates whose '
               'noiseless run ends this close may be selected (while any does).',
               (0.001, 10.0), False),
    'max_tilt_deg': (25.0, 'Largest |roll| or |pitch| of the noiseless prediction of a '
                     'selectable candidate, deg (while any candidate stays within it; 180: '
                     'no limit). Strategy paper ignores it, as the paper had none.',
                     (1.0, 180.0), False),
    'horizon_s': (60.0, 'Plan horizon T (predecessors: 60 s).', (1.0, 600.0), False),
    'dt_s': (0.1, 'Planning model step; the horizon must be a whole number of steps.',
             (0.005, 1.0), False),
    'velocity_weight': (50.0, 'w of eq. (2): weight of the final speed error, s.',
                        (0.0, 10000.0), False),
    'fourier_order': (3, 'Order n of the Fourier basis: 2 (n + 1) parameters per thruster.',
                      (0, 10), False),
    'population_factor': (1.0, 'DE population per island, times the parameter count.',
                          (0.25, 50.0), False),
    'mutation_min': (0.8, 'Lower end of the dithered DE mutation F.', (0.01, 2.0), False),
    'mutation_max': (0.9, 'Upper end of the dithered DE mutation F.', (0.01, 2.0), False),
    'crossover': (0.95, 'DE crossover probability CR.', (0.0, 1.0), False),
    'max_generations': (600, 'DE generation budget.', (1, 1000000), False),
    'deadline_s': (0.8, 'Wall-clock budget of the search; the best so far is used.',
                   (0.05, 600.0), False),
    'refine': (True, 'Polish the distinct DE candidates by Levenberg-Marquardt '
               '(core/planning/refine.py) in the last half of deadline_s; false: DE alone, as '
               'in the paper.', None, False),
    'feedback_seed': (True, 'Seed the search with the re-allocation law flown in the model '
                      '(core/planning/seeding.py); false: random initial populations.', None,
                      False),
    'start_margin_s': (0.2, 'Wall time added to deadline_s before the plan starts (the '
                       'robustness runs and publishing).', (0.0, 60.0), False),
    'min_separation_m': (0.1, 'Candidates must differ by this much somewhere on their path.',
                         (0.0, 100.0), False),
    'covariance_metric': ('product', 'Eq. (4) metric: product, trace, determinant or '
                          'max_eigenvalue.', None, False),
    'seed': (0, 'Seed of the search and of the robustness noise.', (0, 2 ** 31 - 1), False),
    'threads': (1, 'Threads of the rollouts. 1 leaves a core to the executor and DDS: with 2 '
                'on a 2-core computer the 99th percentile of the odometry callback gaps went '
                'over 50 ms while planning (test_recovery_node.py).', (1, 64), False),
    'replan_period_s': (0.0, 'Replan from the odometry this often while executing; 0 = off '
                        '(the paper: one open-loop plan).', (0.0, 3600.0), False),
    'replan_deviation_m': (0.1, 'Replan when the vehicle is this far from the predicted path; '
                           '0 = off (the paper). Half the 0.2 m success radius: with it (and '
                           'replan_end_error_m) the default demo reached the goal on 8 seeds '
                           'of 8; runs that flew one open-loop plan, 1 of 3.', (0.0, 1000.0),
                           False),
    'replan_end_error_m': (0.1, 'Replan when the running plan is predicted to end this far '
                           'from the goal, while more than min_replan_horizon_s is left (the '
                           'running plan seeds the search, so the replan refines it); 0 = off '
                           '(the paper).', (0.0, 1000.0), False),
    'min_replan_horizon_s': (10.0, 'A replan plans over the remaining horizon, at least this.',
                             (0.5, 600.0), False),
    'warm_start': (True, 'Seed the search with the running plan (shifted) and with earlier '
                   'plans for the same fault and a similar relative goal.', None, False),
    'plan_library_size': (50, 'Plans kept for warm starts; 0 = none.', (0, 10000), True),
    'plan_library_file': ('', 'Plan library file written by recovery_campaign --export-plans, '
                          'loaded at start-up to warm-start first plans; empty = none.', None,
                          True),
    'control_rate_hz': (20.0, 'Rate of thruster_setpoints while holding or executing; twice '
                        'the plan step rate at dt = 0.1 s, so a step starts within 50 ms.',
                        (1.0, 1000.0), True),
    'strategy': ('auto', 'What the recovery flies: auto (the robustness selection over every '
                 'candidate strategy: open-loop policies, re-allocation feedback, tracking of '
                 'each policy), or one forced for tuning and comparison: paper (the pipeline '
                 'of the paper whatever refine, feedback_seed, warm_start and the replan '
                 'parameters say: DE alone from random populations, the covariance-selected '
                 'open-loop policy, one plan, no replan), paper_refined (the same selection '
                 'over the refined, seeded candidates, with the replan parameters as set), top1 '
                 '(the noiselessly best policy), reallocation, tracking, mpc (the NMPC peer, '
                 'core/control/mpc.py); reallocation and mpc fly no policy, so they run no '
                 'policy search.', None, False),
    'portfolio_mpc': (False, 'Rate the NMPC peer in the auto portfolio too (by its proxy: 0.5 '
                      'to 1 s more CPU per plan, over the 1 s budget on 2 cores).', None,
                      False),
    'infeasible_action': ('surface', 'What the vehicle does when the thrusters left cannot '
                          'steer it to the goal (the status names the lost directions): '
                          'surface (the vertical thrusters left take it up at '
                          'surface_rate_mps, where it can be found and recovered; a vehicle '
                          'with none left rises by its own buoyancy, if any), hold_depth (they '
                          'hold the depth it had, e.g. under ice or a ship), stop (zero thrust '
                          'everywhere).', None, False),
    'surface_rate_mps': (0.1, 'Ascent rate of infeasible_action surface, m/s (the depth '
                         'reference rises at it; a slow ascent keeps the vehicle level).',
                         (0.01, 1.0), False),
    'mpc_unholdable': (True, 'Under strategy auto, fly the NMPC peer (planned to the mission '
                       'end) for a fault set whose thrusters cannot hold position (a stuck '
                       'thruster nothing opposes), where it reaches the goal more often than '
                       'the portfolio (doc/results.md); without CasADi auto keeps the '
                       'portfolio.', None, False),
    'uncertainty_damping_std': (0.1, 'Std of the damping factor (around 1) each robustness run '
                                'of the portfolio draws (core/model/uncertainty.py: 0.8 at 2 '
                                'sigma).',
                                (0.0, 1.0), False),
    'uncertainty_thrust_std': (0.1, 'Std of the thrust factor (around 1) each robustness run '
                               'of the portfolio draws.', (0.0, 1.0), False),
    'uncertainty_added_mass_std': (0.1, 'Std of the added-mass factor (around 1) each '
                                   'robustness run of the portfolio draws.', (0.0, 1.0), False),
    'uncertainty_current_std': (0.03, 'Std of the current, m/s per horizontal axis, each '
                                'robustness run of the portfolio draws around the estimate '
                                '(0.05 m/s at 1.7 sigma).', (0.0, 2.0), False),
    'status_rate_hz': (5.0, 'Highest rate of recovery/status progress messages.', (0.1, 100.0),
                       False),
}


def default_values() -> dict:
    """Return every parameter at its default."""
    return {name: entry[0] for name, entry in PARAMETERS.items()}


def coerce_value(name: str, value: Any) -> Any:
    """
    Return `value` as the parameter's type; raise ValueError naming the parameter if it is not.

    An integer is accepted for a float parameter (ros2 param set x 1 sends an integer).
    """
    if name not in PARAMETERS:
        raise ValueError(f'unknown parameter {name!r}')
    default = PARAMETERS[name][0]
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if type(value) is not type(default):
        raise ValueError(f'{name} must be a {type(default).__name__}, got {value!r}')
    return value


def check_parameters(values: dict) -> str | None:
    """Return why a full set of parameter values is inconsistent, or None when it is fine."""
    for name, (_, _, bounds, _) in PARAMETERS.items():
        value = values[name]
        if bounds is not None and not (bounds[0] <= value <= bounds[1]):
            return f'{name} must be in [{bounds[0]}, {bounds[1]}], got {value}'
        if isinstance(value, float) and not math.isfinite(value):
            return f'{name} must be finite, got {value}'
    if values['mutation_min'] > values['mutation_max']:
        return (f'mutation_min ({values["mutation_min"]}) must not exceed mutation_max '
                f'({values["mutation_max"]})')
    steps = values['horizon_s'] / values['dt_s']
    if abs(steps - round(steps)) > 1e-6 * steps:
        return (f'horizon_s ({values["horizon_s"]}) must be a whole number of dt_s '
                f'({values["dt_s"]}) steps')
    if values['covariance_metric'] not in COVARIANCE_METRICS:
        return f'covariance_metric must be one of {COVARIANCE_METRICS}'
    if values['strategy'] not in STRATEGIES:
        return f'strategy must be one of {STRATEGIES}, got {values["strategy"]!r}'
    if values['infeasible_action'] not in INFEASIBLE_ACTIONS:
        return (f'infeasible_action must be one of {INFEASIBLE_ACTIONS}, got '
                f'{values["infeasible_action"]!r}')
    return None


def with_overrides(overrides: dict | None = None) -> dict:
    """Return the defaults with `overrides` applied; raise ValueError if the set is invalid."""
    values = default_values()
    for name, value in (overrides or {}).items():
        values[name] = coerce_value(name, value)
    reason = check_parameters(values)
    if reason is not None:
        raise ValueError(reason)
    return values
