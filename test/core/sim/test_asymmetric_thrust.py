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

"""Asymmetric thrust (issue #29 item 3): a propeller that pushes less in reverse, everywhere."""

import copy
import dataclasses
import math

from auv_fault_recovery.core.control import NominalController, PlanarAllocation, \
    ReallocationFeedback
from auv_fault_recovery.core.model import dynamics, FaultState, load_default_vehicle, \
    load_vehicle_config, vehicle_config_from_dict
from auv_fault_recovery.core.sim import batched_rollout, command_noise, CompiledStep, \
    initial_state, RolloutSetup, simulate_step
import numpy as np
import pytest
from repo_paths import REPO_ROOT
import yaml

from ..helpers import assert_feedback_kernel_is_the_reference, \
    assert_open_loop_kernel_is_the_reference, KERNEL_TOLERANCE

GIRONA = load_default_vehicle()
HEAVY_FILE = REPO_ROOT / 'config' / 'bluerov2_heavy.yaml'
FORWARD, REVERSE = 51.5, 40.2       # N, a T200 at 16 V (the vehicle file's source)


def with_thrust(vehicle, forward: float, reverse: float):
    """Return the vehicle with every thruster at these forward and reverse limits."""
    return dataclasses.replace(vehicle, thrusters=tuple(
        dataclasses.replace(t, max_thrust=forward, reverse_thrust=reverse)
        for t in vehicle.thrusters))


HEAVY = with_thrust(load_vehicle_config(HEAVY_FILE), FORWARD, REVERSE)


def heavy_data() -> dict:
    """Return the BlueROV2 Heavy's vehicle file as parsed YAML."""
    return yaml.safe_load(HEAVY_FILE.read_text())


def test_the_vehicle_file_takes_a_reverse_thrust_and_defaults_it_to_the_forward_one() -> None:
    data = heavy_data()
    data['thrusters'][0]['max_thrust'] = FORWARD
    data['thrusters'][0]['reverse_thrust'] = REVERSE
    data['thrusters'][1].pop('reverse_thrust', None)
    vehicle = vehicle_config_from_dict(data)
    assert vehicle.max_thrust[0] == FORWARD and vehicle.reverse_thrust[0] == REVERSE
    assert vehicle.reverse_thrust[1] == vehicle.max_thrust[1]
    assert not vehicle.symmetric_thrust
    assert GIRONA.symmetric_thrust


@pytest.mark.parametrize('value', [0.0, -3.0, 'strong', float('nan')])
def test_a_bad_reverse_thrust_is_rejected_naming_the_thruster(value) -> None:
    data = heavy_data()
    data['thrusters'][2]['reverse_thrust'] = value
    with pytest.raises(ValueError, match=r'thrusters\[2\].*reverse_thrust'):
        vehicle_config_from_dict(data)


def test_the_thrust_law_and_its_inverse_use_the_limit_of_the_rotor_direction() -> None:
    speeds = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
    thrust = dynamics.thrust_from_rotor_speed(speeds, FORWARD, REVERSE)
    np.testing.assert_allclose(thrust, [-REVERSE, -REVERSE / 4, 0.0, FORWARD / 4, FORWARD])
    np.testing.assert_allclose(dynamics.command_for_thrust(thrust, FORWARD, REVERSE), speeds)
    # Equal limits give the bits of the symmetric law.
    np.testing.assert_array_equal(dynamics.thrust_from_rotor_speed(speeds, 90.0, 90.0),
                                  90.0 * np.abs(speeds) * speeds)


def test_a_weaker_rotor_scales_both_limits() -> None:
    thruster = HEAVY.thrusters[0].with_thrust_scaled(0.5)
    assert (thruster.max_thrust, thruster.reverse_thrust) == (FORWARD / 2, REVERSE / 2)
    # A thruster without a reverse limit stays symmetric, scaled or replaced.
    symmetric = GIRONA.thrusters[0]
    for changed in (symmetric.with_thrust_scaled(0.5),
                    dataclasses.replace(symmetric, max_thrust=45.0)):
        vehicle = dataclasses.replace(GIRONA, thrusters=(changed, *GIRONA.thrusters[1:]))
        assert vehicle.symmetric_thrust and vehicle.reverse_thrust[0] == changed.max_thrust


@pytest.mark.parametrize('faults', [
    FaultState.healthy(8),
    FaultState.with_dead(8, [1]).with_fault(4, kind='inverted'),
    FaultState.healthy(8).with_fault(0, kind='stuck', value=-0.4).with_fault(
        2, kind='partial', value=0.5),
])
def test_the_open_loop_kernel_flies_asymmetric_thrust_as_the_reference(faults) -> None:
    start = initial_state(HEAVY, position=(0.0, 0.0, 2.0), velocity=(0.2, -0.1, 0.0, 0, 0, 0.1))
    # 4 s within the bounds: longer, or beyond the bounds, the vehicle tumbles and the two
    # paths' rounding (the kernels' fastmath) grows past 1e-9 whatever the thrust law.
    setup = RolloutSetup(HEAVY, faults, tuple(start), (2.0, -1.0), horizon=4.0)
    rng = np.random.default_rng(11)
    bounds = setup.parameter_bounds()
    thetas = rng.uniform(bounds[:, 0], bounds[:, 1], (3, setup.parameter_count))
    batched = assert_open_loop_kernel_is_the_reference(setup, thetas,
                                                       command_noise(setup, 3, 0.05, 2))
    # Both directions were flown: the reverse limit was exercised.
    commands = batched.commands
    assert commands.min() < -0.3 and commands.max() > 0.3


def test_reverse_thrust_is_weaker_in_the_simulation() -> None:
    # One thruster pushed full forward and full reverse from rest: the surge accelerations
    # differ by the ratio of the limits (one short step, before damping counts).
    vehicle = HEAVY
    healthy = FaultState.healthy(8)
    rest = initial_state(vehicle, position=(0.0, 0.0, 2.0))
    rest[dynamics.STATE_ROTOR_OFFSET:] = 0.0
    surge = []
    for command in (1.0, -1.0):
        state = rest.copy()
        state[dynamics.STATE_ROTOR_OFFSET] = command        # the rotor already spun up
        commands = np.zeros(8)
        commands[0] = command
        after = simulate_step(vehicle, healthy, state, commands, 1e-3)
        surge.append(after[dynamics.STATE_VELOCITY][0])
    assert math.isclose(-surge[0] / surge[1], FORWARD / REVERSE, rel_tol=1e-3)


def test_the_compiled_step_equals_the_scalar_step() -> None:
    faults = FaultState.with_dead(8, [3])
    state = initial_state(HEAVY, position=(0.0, 0.0, 2.0), velocity=(0.1, 0.2, 0, 0, 0, 0.05))
    state[dynamics.STATE_ROTOR_OFFSET:] = np.linspace(-0.8, 0.8, 8)
    commands = np.array([0.7, -0.9, 0.4, 0.0, -0.6, 0.3, -0.2, 1.0])
    expected = simulate_step(HEAVY, faults, state, commands, 0.05)
    np.testing.assert_allclose(CompiledStep(HEAVY, faults).step(state, commands, 0.05),
                               expected, **KERNEL_TOLERANCE)


def test_the_feedback_kernel_flies_asymmetric_thrust_as_the_reference() -> None:
    faults = FaultState.with_dead(8, [2])
    start = initial_state(HEAVY, position=(0.0, 0.0, 2.0))
    setup = RolloutSetup(HEAVY, faults, tuple(start), (-2.0, 1.5), horizon=8.0)
    law = ReallocationFeedback(HEAVY, faults, (-2.0, 1.5, 2.0), 2.0)
    assert_feedback_kernel_is_the_reference(setup, law, command_noise(setup, 2, 0.05, 9))


def test_the_planar_allocation_inverts_each_direction_with_its_own_limit() -> None:
    allocation = PlanarAllocation(HEAVY, FaultState.with_dead(8, [0]), 1e-9)
    columns = list(allocation.columns)
    np.testing.assert_allclose(allocation.force_max, HEAVY.max_thrust[columns])
    np.testing.assert_allclose(allocation.force_min, -HEAVY.reverse_thrust[columns])
    phi = np.array([30.0, -30.0, 10.0])
    np.testing.assert_allclose(allocation.thrust(allocation.commands(phi)), phi)
    assert abs(allocation.commands(phi)[1]) > abs(allocation.commands(phi)[0])


def test_the_nominal_controller_asks_more_command_for_reverse_thrust() -> None:
    controller = NominalController.for_faults(HEAVY, FaultState.healthy(8))
    forward = controller.allocate(np.array([20.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    backward = controller.allocate(np.array([-20.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    # The same wrench either way: the thrusters running in reverse need more command.
    horizontal = list(HEAVY.indices_in_group('horizontal'))
    thrust = dynamics.thrust_from_rotor_speed(forward, HEAVY.max_thrust, HEAVY.reverse_thrust)
    wrench = HEAVY.thruster_allocation @ thrust
    assert math.isclose(wrench[0], 20.0, rel_tol=1e-6)
    assert not np.allclose(np.abs(forward[horizontal]), np.abs(backward[horizontal]))


def test_the_nmpc_model_pushes_each_direction_with_its_own_limit() -> None:
    pytest.importorskip('casadi')
    from auv_fault_recovery.core.control import MpcSettings
    from auv_fault_recovery.core.control.mpc_model import ReducedModel
    faults = FaultState.with_dead(8, [0])
    settings = dataclasses.replace(MpcSettings(), model_rotor_lag=False)
    models = {name: ReducedModel(vehicle, faults, settings) for name, vehicle in (
        ('asymmetric', HEAVY), ('forward', with_thrust(HEAVY, FORWARD, FORWARD)),
        ('reverse', with_thrust(HEAVY, REVERSE, REVERSE)))}
    z0 = np.zeros(6)
    for sign, like in ((1.0, 'forward'), (-1.0, 'reverse')):
        command = np.full(models['asymmetric'].control_size, 0.6 * sign)
        np.testing.assert_allclose(models['asymmetric'].step_numpy(z0, command, (0.0, 0.0)),
                                   models[like].step_numpy(z0, command, (0.0, 0.0)),
                                   rtol=1e-12, atol=1e-15)


def test_a_symmetric_vehicle_is_flown_bit_for_bit_as_before() -> None:
    # The Girona 500 states no reverse thrust: its thrust law, allocation and rollouts are
    # those of one symmetric limit (the kernels pick the same gain for either sign).
    explicit = with_thrust(GIRONA, GIRONA.max_thrust[0], GIRONA.max_thrust[0])
    faults = FaultState.with_dead(5, [0])
    start = tuple(initial_state(GIRONA, position=(0.0, 0.0, 5.0)))
    thetas = np.random.default_rng(4).uniform(-1, 1, (2, RolloutSetup(
        GIRONA, faults, start, (3.0, 0.0)).parameter_count))
    runs = [batched_rollout(RolloutSetup(v, faults, start, (3.0, 0.0), horizon=5.0),
                            copy.copy(thetas), record=True) for v in (GIRONA, explicit)]
    np.testing.assert_array_equal(runs[0].states, runs[1].states)
