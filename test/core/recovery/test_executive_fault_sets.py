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


"""Several faults at once through the executive (issue #30 item 3): deterministic, no ROS."""

from auv_fault_recovery.core.model import FaultState
from auv_fault_recovery.core.recovery import Mode, PlanKind, run_request
import numpy as np

from .test_executive import complete, N, started, VEHICLE

SURGE_PORT, HEAVE_BOW, SWAY = (VEHICLE.thruster_names.index(name)
                               for name in ('surge_port', 'heave_bow', 'sway'))
TWO = FaultState.with_dead(N, [SURGE_PORT]).with_fault(SWAY, kind='partial', value=0.5)


def test_two_faults_told_at_once_are_planned_and_flown_together() -> None:
    # Re-allocation over what is left (surge_starboard, and sway at half efficiency): its plan
    # does not depend on the toy search budget of these tests.
    executive = started(faults=TWO, strategy='reallocation')
    [request] = complete(executive, 0.1)
    assert request.kind == PlanKind.PLAN and executive.mode == Mode.EXECUTING
    plan = executive.active.plan
    assert plan.setup.faults == TWO and SURGE_PORT not in plan.setup.driven
    assert SWAY in plan.setup.driven
    # It reaches the goal in its own (noiseless) model with both faults in it.
    assert plan.predicted_final_error < 0.2
    command = executive.tick(request.start_s + 0.05)
    assert command[SURGE_PORT] == 0.0


def test_a_refinement_of_one_of_two_faults_is_checked_not_replanned_from_scratch() -> None:
    executive = started(faults=TWO)
    [first] = complete(executive, 0.1)
    now = first.start_s + 0.5
    executive.tick(now)
    refined = TWO.with_fault(SWAY, kind='partial', value=0.48)
    executive.on_faults(now, refined)
    assert executive.mode == Mode.EXECUTING          # no new hold
    executive.tick(now + 0.05)
    for request in executive.take_requests():       # at most a warm update, never a plan
        assert request.kind == PlanKind.UPDATE


def test_a_second_failure_during_the_recovery_plans_afresh_for_both() -> None:
    executive = started(faults=FaultState.with_dead(N, [SURGE_PORT]))
    [first] = complete(executive, 0.1)
    now = first.start_s + 0.5
    executive.tick(now)
    executive.on_faults(now, TWO)
    assert executive.mode == Mode.PLANNING
    horizontal = list(VEHICLE.indices_in_group('horizontal'))
    np.testing.assert_array_equal(executive.tick(now + 0.05)[horizontal], 0.0)   # the hold
    [fresh] = executive.take_requests()
    assert fresh.kind == PlanKind.PLAN
    plan, failure = run_request(executive, fresh, now + 0.1)
    executive.on_plan_result(now + 0.1, fresh, plan, failure)
    assert executive.mode == Mode.EXECUTING and executive.active.plan.setup.faults == TWO


def test_a_second_failure_that_leaves_the_plane_unsteerable_fails_with_the_reason() -> None:
    executive = started(faults=FaultState.with_dead(N, [SURGE_PORT]))
    [first] = complete(executive, 0.1)
    now = first.start_s + 0.5
    executive.tick(now)
    executive.on_faults(now, FaultState.with_dead(N, [SURGE_PORT, SWAY]))
    # At once: no plan is requested for a set nothing can steer.
    assert executive.take_requests() == []
    assert executive.mode == Mode.FAILED
    assert executive.reason.startswith('infeasible') and 'surge_starboard' in executive.reason
    assert 'lost directions' in executive.reason and 'fallback (surface)' in executive.reason
    # The horizontal thrusters are off; the vertical ones take it up (the default fallback).
    command = executive.tick(now + 0.2)
    horizontal = list(VEHICLE.indices_in_group('horizontal'))
    np.testing.assert_array_equal(command[horizontal], 0.0)


def test_a_horizontal_and_a_vertical_fault_hold_depth_on_the_vertical_left() -> None:
    both = FaultState.with_dead(N, [SURGE_PORT, HEAVE_BOW])
    executive = started(faults=both)
    [request] = complete(executive, 0.1)
    assert executive.mode == Mode.EXECUTING
    deeper = executive.active.plan.setup.start
    state = np.array(deeper)
    state[2] += 0.5                                  # 0.5 m below the depth to hold
    executive.on_odometry(request.start_s, state)
    command = executive.tick(request.start_s + 0.05)
    heave_stern = VEHICLE.thruster_names.index('heave_stern')
    assert command[HEAVE_BOW] == 0.0 and command[heave_stern] != 0.0
    assert executive.active.plan.setup.faults == both
