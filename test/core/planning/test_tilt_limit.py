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

"""The tilt limit of the selection (issue #29 item 4): a plan that rolls over is not flown."""

import dataclasses
import math

from auv_fault_recovery.core.model import dynamics, FaultState, load_vehicle_config
from auv_fault_recovery.core.planning import plan_recovery, PlannerSettings, score_portfolio, \
    SearchSettings
from auv_fault_recovery.core.planning.planner import selectable_mask
from auv_fault_recovery.core.planning.portfolio import selectable
from auv_fault_recovery.core.recovery import ExecutiveSettings
from auv_fault_recovery.core.sim import initial_state, RolloutSetup, tilt_and_depth_error
import numpy as np
import pytest
from repo_paths import REPO_ROOT

HEAVY = load_vehicle_config(REPO_ROOT / 'config' / 'bluerov2_heavy.yaml')


def test_tilt_and_depth_error_are_the_largest_over_each_trajectory() -> None:
    start = initial_state(HEAVY, position=(0.0, 0.0, 2.0))
    states = np.tile(start, (2, 4, 1))
    states[0, 2, dynamics.STATE_QUATERNION] = dynamics.euler_to_quaternion(
        math.radians(12.0), math.radians(-3.0), 1.0)
    states[1, 1, dynamics.STATE_QUATERNION] = dynamics.euler_to_quaternion(
        math.radians(2.0), math.radians(-20.0), -2.0)
    states[1, 3, 2] = 2.35
    tilt, depth = tilt_and_depth_error(states, 2.0)
    np.testing.assert_allclose(tilt, [12.0, 20.0], atol=1e-9)
    np.testing.assert_allclose(depth, [0.0, 0.35], atol=1e-12)


def test_level_candidates_first_then_the_reaching_ones_among_them() -> None:
    errors = np.array([0.05, 0.1, 0.5, 0.02])
    tilt = np.array([40.0, 10.0, 5.0, 30.0])
    # Level: the second and third; of them only the second reaches.
    assert selectable_mask(errors, tilt, 0.2, 25.0).tolist() == [False, True, False, False]
    # Level ones that do not reach are still preferred to the tilted ones that do.
    assert selectable_mask(errors, np.array([40.0, 30.0, 5.0, 30.0]), 0.2, 25.0).tolist() == \
        [False, False, True, False]
    # None level: the reaching ones, as without the limit.
    assert selectable_mask(errors, np.full(4, 90.0), 0.2, 25.0).tolist() == \
        [True, True, False, True]
    # The portfolio's mask keeps the limit beneath its share rule.
    shares = np.array([1.0, 0.8, 0.9, 1.0])
    assert selectable(errors, shares, 0.2, tilt, 25.0).tolist() == [False, True, False, False]
    assert selectable(errors, shares, 0.2).tolist() == [True, False, False, True]


@pytest.mark.parametrize('value', [0.0, -5.0, 200.0, float('nan')])
def test_a_bad_tilt_limit_is_rejected(value) -> None:
    with pytest.raises(ValueError, match='max_tilt_deg'):
        PlannerSettings(max_tilt_deg=value)


def test_the_parameter_reaches_the_planner_but_not_the_papers_pipeline() -> None:
    assert ExecutiveSettings.from_values({'max_tilt_deg': 12.0}).planner.max_tilt_deg == 12.0
    paper = ExecutiveSettings.from_values({'max_tilt_deg': 12.0, 'strategy': 'paper'})
    assert paper.planner.max_tilt_deg == 180.0


@pytest.fixture(scope='module')
def heavy_plans():
    """Return one BlueROV2 plan without a tilt limit and its setup (a dead thruster)."""
    faults = FaultState.with_dead(8, [HEAVY.thruster_names.index('h_front_starboard')])
    start = tuple(initial_state(HEAVY, position=(0.0, 0.0, 2.0)))
    setup = RolloutSetup(HEAVY, faults, start, (3.0, 0.0), horizon=20.0)
    settings = PlannerSettings(search=SearchSettings(max_generations=30, seed=2),
                               max_tilt_deg=180.0, refine=False)
    return setup, settings, plan_recovery(setup, settings)


def test_a_plan_records_each_candidates_tilt_and_depth_error(heavy_plans) -> None:
    setup, _, plan = heavy_plans
    assert plan.candidate_tilt_deg.shape == (len(plan.candidate_thetas),)
    # The selected one's record is that of what flies, recomputed from its prediction.
    selected = plan.table.selected
    tilt, depth = plan.predicted_attitude
    assert math.isclose(plan.candidate_tilt_deg[selected], tilt, rel_tol=1e-9)
    assert math.isclose(plan.candidate_depth_error_m[selected], depth, rel_tol=1e-9)
    assert plan.summary()['predicted_max_tilt_deg'] == tilt


def test_a_candidate_beyond_the_limit_is_not_selected(heavy_plans) -> None:
    setup, settings, free = heavy_plans
    # Without a limit this search (seed 2, 30 generations) selects a candidate tilting past
    # 16 deg while another stays below: the limit must move the selection to a level one.
    limit = 16.0
    tilts = free.candidate_tilt_deg
    assert tilts[free.table.selected] > limit and tilts.min() <= limit, tilts
    limited = plan_recovery(setup, dataclasses.replace(settings, max_tilt_deg=limit))
    np.testing.assert_array_equal(limited.candidate_thetas, free.candidate_thetas)
    assert limited.candidate_tilt_deg[limited.table.selected] <= limit
    assert limited.predicted_attitude[0] <= limit
    # The portfolio keeps the limit over every strategy it scores.
    outcome = score_portfolio(limited, 6, 0.05, 1, 0.5, 'product', 0.2, max_tilt_deg=limit)
    tilt = tilt_and_depth_error(outcome.predicted_states, setup.start[2])[0]
    assert tilt[outcome.table.selected] <= limit, tilt
