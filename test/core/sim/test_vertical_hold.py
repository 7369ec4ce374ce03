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

"""The vertical group's hold (core/sim/vertical_hold.py): its allocation, kernels and oracle."""

import math

from auv_fault_recovery.core.control import ReallocationFeedback
from auv_fault_recovery.core.model import dynamics, FaultState, load_default_vehicle, \
    load_vehicle_config
from auv_fault_recovery.core.sim import batched_rollout, command_noise, depth_hold_law, \
    initial_state, RolloutSetup
from auv_fault_recovery.core.sim.vertical_hold import depth_signs, vertical_gains, VERTICAL_ROWS
import numpy as np
import pytest
from repo_paths import REPO_ROOT

from ..helpers import assert_feedback_kernel_is_the_reference, \
    assert_open_loop_kernel_is_the_reference

GIRONA = load_default_vehicle()
HEAVY = load_vehicle_config(REPO_ROOT / 'config' / 'bluerov2_heavy.yaml')


def tilted_state(vehicle, roll_deg: float = 8.0, pitch_deg: float = -5.0) -> np.ndarray:
    """Return a state at 2 m, rolled and pitched, turning and sinking a little."""
    state = initial_state(vehicle, position=(0.0, 0.0, 2.0),
                          velocity=(0.1, 0.0, 0.05, 0.02, -0.03, 0.01))
    state[dynamics.STATE_QUATERNION] = dynamics.euler_to_quaternion(
        math.radians(roll_deg), math.radians(pitch_deg), 0.3)
    return state


def wrench_of(vehicle, faults) -> np.ndarray:
    """Return the (Z, K, M) wrench per unit command, (3, n), of the usable vertical thrusters."""
    usable = np.zeros(vehicle.thruster_count, dtype=bool)
    usable[list(vehicle.indices_in_group('vertical'))] = True
    usable &= np.asarray(faults.controllable())
    return vehicle.thruster_allocation[list(VERTICAL_ROWS)] * \
        (faults.thrust_gain() * vehicle.max_thrust) * usable


def test_without_an_attitude_hold_the_depth_hold_is_the_one_before() -> None:
    # The Girona 500 has no attitude hold: G is each vertical thruster's sign, nothing else,
    # and a thruster's command is the old law's, bit for bit (inverted ones reversed).
    faults = FaultState.healthy(5).with_fault(2, kind='inverted')
    gains = vertical_gains(GIRONA, faults)
    signs = depth_signs(GIRONA, faults)
    vertical = list(GIRONA.indices_in_group('vertical'))
    np.testing.assert_array_equal(gains[vertical, 0], signs[vertical])
    assert not np.any(np.delete(gains, vertical, axis=0)) and not np.any(gains[:, 1:])
    state = tilted_state(GIRONA)
    for j in vertical:
        old = signs[j] * (-GIRONA.depth_hold.kp * (state[2] - 1.5) -
                          GIRONA.depth_hold.kd * state[9])
        assert depth_hold_law(GIRONA, faults, j, state, 1.5) == old


@pytest.mark.parametrize('dead', [None, 'v_front_starboard'])
def test_the_attitude_columns_ask_for_roll_and_pitch_alone(dead) -> None:
    # Four vertical thrusters (or three, one dead) give heave, roll and pitch independently:
    # each column of G is the wrench it asks for and nothing else; the heave column is the
    # depth hold's sign pattern (what every thruster at sign_j d_z gave).
    faults = FaultState.healthy(8) if dead is None else \
        FaultState.with_dead(8, [HEAVY.thruster_names.index(dead)])
    gains = vertical_gains(HEAVY, faults)
    wrench = wrench_of(HEAVY, faults)
    produced = wrench @ gains            # (3 rows Z, K, M) x (3 demands)
    heave = wrench[0] @ np.where(faults.controllable(), depth_signs(HEAVY, faults), 0.0)
    np.testing.assert_allclose(produced, np.diag([heave, np.abs(wrench[1]).sum(),
                                                  np.abs(wrench[2]).sum()]), atol=1e-9)
    if dead is None:
        vertical = list(HEAVY.indices_in_group('vertical'))
        np.testing.assert_allclose(gains[vertical, 0], depth_signs(HEAVY, faults)[vertical])
    else:
        assert not np.any(gains[HEAVY.thruster_names.index(dead)])


def test_two_verticals_left_hold_the_depth_first() -> None:
    # Two of four left cannot give heave, roll and pitch: the depth comes first (weighted).
    names = ['v_front_starboard', 'v_rear_port']
    faults = FaultState.with_dead(8, [HEAVY.thruster_names.index(n) for n in names])
    produced = wrench_of(HEAVY, faults) @ vertical_gains(HEAVY, faults)
    heave_alone = produced[:, 0]        # what a pure depth demand makes them do
    assert heave_alone[0] > 0.0
    assert abs(heave_alone[0]) > 10.0 * max(abs(heave_alone[1]), abs(heave_alone[2]))


@pytest.mark.parametrize('faults', [
    FaultState.healthy(8),
    FaultState.with_dead(8, [1]).with_fault(5, kind='partial', value=0.6),
    FaultState.healthy(8).with_fault(6, kind='inverted').with_fault(0, kind='stuck', value=0.3),
])
def test_the_open_loop_kernel_flies_the_attitude_hold_as_the_reference(faults) -> None:
    setup = RolloutSetup(HEAVY, faults, tuple(tilted_state(HEAVY)), (2.0, 1.0), horizon=6.0)
    rng = np.random.default_rng(3)
    bounds = setup.parameter_bounds()
    thetas = 1.5 * rng.uniform(bounds[:, 0], bounds[:, 1], (3, setup.parameter_count))
    assert_open_loop_kernel_is_the_reference(setup, thetas, command_noise(setup, 3, 0.05, 7))


def test_the_feedback_kernel_flies_the_attitude_hold_as_the_reference() -> None:
    faults = FaultState.with_dead(8, [2])
    setup = RolloutSetup(HEAVY, faults, tuple(tilted_state(HEAVY)), (2.0, 1.0), horizon=6.0)
    law = ReallocationFeedback(HEAVY, faults, (2.0, 1.0, 2.0), 2.0)
    assert_feedback_kernel_is_the_reference(setup, law, command_noise(setup, 2, 0.05, 5))


def test_an_attitude_hold_keeps_the_heavy_level_where_none_did_not() -> None:
    # The same open-loop policy flown with and without the hold: the vehicle file's hold keeps
    # it within a few degrees; without it (all gains 0) the horizontal thrust tips it over.
    import dataclasses
    from auv_fault_recovery.core.model import AttitudeHold
    faults = FaultState.with_dead(8, [0])
    start = tuple(initial_state(HEAVY, position=(0.0, 0.0, 2.0)))
    bounds = RolloutSetup(HEAVY, faults, start, (3.0, 0.0)).parameter_bounds()
    theta = 0.5 * np.random.default_rng(1).uniform(bounds[:, 0], bounds[:, 1])
    tilts = []
    for vehicle in (HEAVY, dataclasses.replace(HEAVY, attitude_hold=AttitudeHold())):
        setup = RolloutSetup(vehicle, faults, start, (3.0, 0.0), horizon=20.0)
        states = batched_rollout(setup, theta[None], record=True).states[0]
        euler = dynamics.quaternion_to_euler(states[:, 3:7])
        tilts.append(np.degrees(np.abs(euler[:, :2]).max()))
    held, free = tilts
    assert held < 15.0 < free, tilts


def test_the_hold_says_what_the_verticals_left_give_up() -> None:
    from auv_fault_recovery.core.sim import vertical_hold_limits
    index = HEAVY.thruster_names.index
    assert vertical_hold_limits(HEAVY, FaultState.healthy(8)) == ''
    # Three of four still hold depth, roll and pitch; two cannot: depth first.
    assert vertical_hold_limits(HEAVY, FaultState.with_dead(8, [index('v_front_port')])) == ''
    two = FaultState.with_dead(8, [index('v_front_starboard'), index('v_rear_port')])
    assert 'depth first' in vertical_hold_limits(HEAVY, two)
    # The Girona 500 holds only depth, which one heave thruster of two still does.
    assert vertical_hold_limits(GIRONA, FaultState.with_dead(5, [2])) == ''
    assert 'buoyancy' in vertical_hold_limits(GIRONA, FaultState.with_dead(5, [2, 3]))
