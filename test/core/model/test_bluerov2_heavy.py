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

"""The bundled BlueROV2 Heavy: layout, allocation, trim and its depth hold in the model."""

from auv_fault_recovery.core.model import dynamics, FaultState, load_vehicle_config, \
    VehicleConfig
from auv_fault_recovery.core.sim import hold_commands, initial_state, simulate_step
import numpy as np
import pytest
from repo_paths import REPO_ROOT

CONFIG = REPO_ROOT / 'config' / 'bluerov2_heavy.yaml'

# ArduSub's SUB_FRAME_VECTORED_6DOF motor factors (AP_Motors6DOF.cpp), motors 1..8:
# (roll, pitch, yaw, throttle, forward, lateral); throttle is positive up, the others FRD.
ARDUSUB_FACTORS = np.array([
    [0, 0, 1, 0, -1, 1],
    [0, 0, -1, 0, -1, -1],
    [0, 0, -1, 0, 1, 1],
    [0, 0, 1, 0, 1, -1],
    [1, -1, 0, -1, 0, 0],
    [-1, -1, 0, -1, 0, 0],
    [1, 1, 0, -1, 0, 0],
    [-1, 1, 0, -1, 0, 0],
])

# The tolerance the file states for its neutral trim: |B - W| <= 1 % of W.
BUOYANCY_TOLERANCE = 0.01


@pytest.fixture(scope='module')
def heavy() -> VehicleConfig:
    """Return the bundled BlueROV2 Heavy."""
    return load_vehicle_config(CONFIG)


def test_file_loads_with_eight_thrusters_four_per_group(heavy: VehicleConfig) -> None:
    assert heavy.name == 'bluerov2_heavy'
    assert heavy.thruster_count == 8
    assert heavy.indices_in_group('horizontal') == (0, 1, 2, 3)
    assert heavy.indices_in_group('vertical') == (4, 5, 6, 7)
    # A T200 at 16 V pushes 51.5 N forward and 40.2 N in reverse.
    np.testing.assert_allclose(heavy.max_thrust, 51.5)
    np.testing.assert_allclose(heavy.reverse_thrust, 40.2)


def test_horizontal_thrusters_span_surge_sway_and_yaw(heavy: VehicleConfig) -> None:
    planar = heavy.thruster_allocation[[0, 1, 5]][:, list(heavy.indices_in_group('horizontal'))]
    assert np.linalg.matrix_rank(planar) == 3
    # Vectored at 45 degrees in the body x-y plane: no vertical push.
    horizontal = heavy.thruster_allocation[:3, list(heavy.indices_in_group('horizontal'))]
    np.testing.assert_allclose(horizontal[2], 0.0)
    np.testing.assert_allclose(np.abs(horizontal[:2]), np.sqrt(0.5))


def test_vertical_thrusters_span_heave_roll_and_pitch(heavy: VehicleConfig) -> None:
    vertical = heavy.thruster_allocation[[2, 3, 4]][:, list(heavy.indices_in_group('vertical'))]
    assert np.linalg.matrix_rank(vertical) == 3


def test_directions_agree_with_ardusub_motor_factors(heavy: VehicleConfig) -> None:
    b = heavy.thruster_allocation
    # B's rows in ArduSub's order: K, M, N, -Z (throttle is up), X, Y.
    ardusub_rows = np.stack([b[3], b[4], b[5], -b[2], b[0], b[1]], axis=1)
    nonzero = ARDUSUB_FACTORS != 0
    np.testing.assert_array_equal(np.sign(ardusub_rows[nonzero]), ARDUSUB_FACTORS[nonzero])


def test_neutrally_buoyant_with_the_cog_one_centimetre_below_the_cob(
        heavy: VehicleConfig) -> None:
    assert abs(heavy.buoyancy - heavy.weight) <= BUOYANCY_TOLERANCE * heavy.weight
    offset = np.subtract(heavy.center_of_gravity, heavy.center_of_buoyancy)
    np.testing.assert_allclose(offset, [0.0, 0.0, 0.01])


@pytest.mark.parametrize('offset', [0.5, -0.5])
def test_depth_hold_from_half_a_metre_ends_within_5_cm_in_30_s(heavy: VehicleConfig,
                                                               offset: float) -> None:
    faults = FaultState.healthy(heavy.thruster_count)
    z_ref, dt = 10.0, 0.1
    state = initial_state(heavy, position=(0.0, 0.0, z_ref + offset))
    depths, tilts = [], []
    for _ in range(300):
        state = simulate_step(heavy, faults, state, hold_commands(heavy, faults, state, z_ref),
                              dt)
        depths.append(state[2])
        tilts.append(np.abs(dynamics.quaternion_to_euler(state[3:7])[:2]).max())
    error = np.array(depths) - z_ref
    assert abs(error[-1]) < 0.05
    # Damped: it does not swing through z_ref by more than the final tolerance.
    assert np.max(-np.sign(offset) * error) < 0.05
    # The four verticals are placed symmetrically: holding depth alone tilts nothing.
    assert max(tilts) < 1e-6
