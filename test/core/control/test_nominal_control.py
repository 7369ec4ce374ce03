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

"""The nominal go-to-point controller and its pseudo-inverse allocation, on the core model."""

from auv_fault_recovery.core.control import CONTROLLED_AXES, NominalController, NominalGains
from auv_fault_recovery.core.model import FaultState, load_default_vehicle
from auv_fault_recovery.core.sim import rollout
import numpy as np
import pytest

DT = 0.02          # s, the mock vehicle's default step
HORIZON = 60.0     # s
VEHICLE = load_default_vehicle()
N = VEHICLE.thruster_count


def fly(controller: NominalController, goal, start=(0.0, 0.0, 0.0), yaw=0.0,
        faults: FaultState | None = None, noise_std: float = 0.0, seed: int = 0) -> tuple:
    """Close the loop on the core model for HORIZON s; return (states, commands)."""
    faults = FaultState.healthy(N) if faults is None else faults
    rng = np.random.default_rng(seed)
    state = rollout.initial_state(VEHICLE, position=start, euler=(0.0, 0.0, yaw))
    states, commands = [state], []
    for _ in range(int(round(HORIZON / DT))):
        command = controller.command(state, np.asarray(goal, dtype=float))
        commands.append(command)
        state = rollout.simulate_step(VEHICLE, faults, state,
                                      command + rng.normal(0.0, noise_std, N), DT)
        states.append(state)
    return np.array(states), np.array(commands)


def random_state(rng: np.random.Generator) -> np.ndarray:
    """Return a state anywhere nearby, at any attitude within 0.3 rad roll/pitch, moving."""
    euler = (rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-np.pi, np.pi))
    velocity = np.concatenate([rng.uniform(-0.8, 0.8, 3), rng.uniform(-0.5, 0.5, 3)])
    return rollout.initial_state(VEHICLE, position=rng.uniform(-10.0, 10.0, 3), euler=euler,
                                 velocity=velocity, rotor_speeds=rng.uniform(-1.0, 1.0, N))


@pytest.mark.parametrize('goal, yaw', [
    ((5.0, 0.0, 0.0), 0.0),            # straight ahead
    ((0.0, 5.0, 0.0), 0.0),            # a quarter turn first
    ((-3.0, -4.0, 1.0), 1.0),          # behind, and 1 m deeper
])
@pytest.mark.parametrize('noise_std', [0.0, 0.02])
def test_healthy_vehicle_reaches_a_goal_5_m_away(goal, yaw, noise_std) -> None:
    states, commands = fly(NominalController(VEHICLE), goal, yaw=yaw, noise_std=noise_std)
    final = states[-1]
    assert np.linalg.norm(final[:3] - np.array(goal)) < 0.2
    assert np.linalg.norm(rollout.horizontal_velocity(final)) < 0.05
    assert np.all(np.isfinite(states))
    assert np.all(commands >= VEHICLE.command_min) and np.all(commands <= VEHICLE.command_max)


def test_slows_down_near_the_goal_and_stops_without_overshoot() -> None:
    goal = np.array([5.0, 0.0, 0.0])
    states, _ = fly(NominalController(VEHICLE), goal)
    along = states[:, 0]
    assert along.max() < goal[0] + 0.1                  # stops within 0.1 m of the goal
    speed = np.linalg.norm(rollout.horizontal_velocity(states), axis=1)
    distance = np.linalg.norm(states[:, :2] - goal[:2], axis=1)
    cruise = speed[distance > 3.0].max()
    assert cruise > 0.3                                 # it does get going
    assert speed[distance < 0.3].max() < 0.5 * cruise   # and slows down before the goal
    assert distance[-1] < 0.01


@pytest.mark.parametrize('masked', range(N))
def test_masked_thruster_gets_exactly_zero(masked) -> None:
    mask = np.ones(N, dtype=bool)
    mask[masked] = False
    controller = NominalController(VEHICLE, usable_mask=mask)
    rng = np.random.default_rng(masked)
    for _ in range(200):
        command = controller.command(random_state(rng), rng.uniform(-10.0, 10.0, 3))
        assert command[masked] == 0.0
        assert np.all(np.isfinite(command))


def test_commands_stay_within_the_limits() -> None:
    rng = np.random.default_rng(7)
    for mask in (None, FaultState.with_dead(N, [0]).controllable(),
                 FaultState.with_dead(N, [2, 4]).controllable()):
        controller = NominalController(VEHICLE, usable_mask=mask)
        for _ in range(300):
            command = controller.command(random_state(rng), rng.uniform(-50.0, 50.0, 3))
            assert np.all(command >= VEHICLE.command_min)
            assert np.all(command <= VEHICLE.command_max)


def realised_wrench(command: np.ndarray, faults: FaultState) -> np.ndarray:
    """Return the steady wrench (X, Y, Z, N) the commands give with the rotors settled."""
    forces = rollout.thruster_forces(VEHICLE, faults, rollout.saturate(VEHICLE, faults, command))
    return (VEHICLE.thruster_allocation @ forces)[list(CONTROLLED_AXES)]


@pytest.mark.parametrize('faults', [
    FaultState.healthy(N),
    FaultState.healthy(N).with_fault(0, kind='partial', value=0.5),
    FaultState.healthy(N).with_fault(1, kind='inverted'),
    FaultState.healthy(N).with_fault(2, kind='dead'),
])
def test_allocation_realises_a_reachable_wrench_with_known_faults(faults) -> None:
    controller = NominalController.for_faults(VEHICLE, faults)
    wrench = np.array([30.0, 5.0, -20.0, 3.0])          # within every thruster's limits
    command = controller.allocate(wrench)
    np.testing.assert_allclose(realised_wrench(command, faults), wrench, atol=1e-9)
    for i in np.flatnonzero(~faults.controllable()):
        assert command[i] == 0.0


def test_re_allocation_without_a_surge_thruster_stays_well_behaved() -> None:
    faults = FaultState.with_dead(N, [0])
    controller = NominalController.for_faults(VEHICLE, faults)
    assert controller.reachable_axes == ('surge', 'sway', 'heave', 'yaw')
    states, commands = fly(controller, (5.0, 0.0, 0.0), faults=faults)
    assert np.all(np.isfinite(states))
    assert np.all(commands[:, 0] == 0.0)
    assert np.all(np.abs(commands) <= 1.0)
    assert np.abs(states[:, 7:10]).max() < 1.0          # no runaway
    assert abs(states[:, 2]).max() < 0.2                # the depth hold still works


def test_unreachable_axes_are_dropped() -> None:
    heave_only = np.zeros(N, dtype=bool)
    heave_only[list(VEHICLE.indices_in_group('vertical'))] = True
    controller = NominalController(VEHICLE, usable_mask=heave_only)
    assert controller.reachable_axes == ('heave',)
    command = controller.allocate(np.array([100.0, 100.0, 10.0, 20.0]))
    np.testing.assert_allclose(realised_wrench(command, FaultState.healthy(N)),
                               [0.0, 0.0, 10.0, 0.0], atol=1e-9)
    nothing = NominalController(VEHICLE, usable_mask=np.zeros(N, dtype=bool))
    assert nothing.reachable_axes == ()
    state = rollout.initial_state(VEHICLE)
    assert np.all(nothing.command(state, np.array([5.0, 0.0, 0.0])) == 0.0)


def test_nearly_singular_allocation_gives_no_huge_command() -> None:
    """PX4 #28589: an axis only a near-zero column reaches is dropped, not inverted."""
    gain = np.ones(N)
    sway = VEHICLE.thruster_names.index('sway')
    gain[sway] = 1e-6                                    # sway barely acts on the vehicle
    controller = NominalController(VEHICLE, thrust_gain=gain)
    command = controller.allocate(np.array([0.0, 10.0, 0.0, 0.0]))
    assert abs(command[sway]) < 0.01                     # a plain inverse would saturate it
    naive = np.linalg.pinv(VEHICLE.thruster_allocation[list(CONTROLLED_AXES)] * gain)
    assert abs(naive[sway] @ np.array([0.0, 10.0, 0.0, 0.0])) > 1e6


def test_stuck_and_dead_thrusters_are_left_out_by_for_faults() -> None:
    faults = FaultState.healthy(N).with_fault(0, kind='stuck', value=0.3).with_fault(
        4, kind='dead')
    controller = NominalController.for_faults(VEHICLE, faults)
    assert list(controller.usable_mask) == [False, True, True, True, False]
    rng = np.random.default_rng(3)
    for _ in range(50):
        command = controller.command(random_state(rng), rng.uniform(-5.0, 5.0, 3))
        assert command[0] == 0.0 and command[4] == 0.0


def test_bad_input_raises_value_error() -> None:
    controller = NominalController(VEHICLE)
    state = rollout.initial_state(VEHICLE)
    with pytest.raises(ValueError, match='state'):
        controller.command(state[:-1], np.zeros(3))
    bad_state = state.copy()
    bad_state[0] = np.nan
    with pytest.raises(ValueError, match='state'):
        controller.command(bad_state, np.zeros(3))
    with pytest.raises(ValueError, match='goal'):
        controller.command(state, np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match='goal'):
        controller.command(state, np.zeros(2))
    with pytest.raises(ValueError, match='wrench'):
        controller.allocate(np.zeros(6))
    with pytest.raises(ValueError, match='usable_mask'):
        NominalController(VEHICLE, usable_mask=np.ones(N - 1, dtype=bool))
    with pytest.raises(ValueError, match='thrust_gain'):
        NominalController(VEHICLE, thrust_gain=np.full(N, np.inf))
    with pytest.raises(ValueError, match='max_speed'):
        NominalGains(max_speed=-1.0)
    with pytest.raises(ValueError, match='rcond'):
        NominalGains(rcond=1.0)
    with pytest.raises(ValueError, match='thrusters'):
        NominalController.for_faults(VEHICLE, FaultState.healthy(N + 1))


def test_desired_velocity_respects_the_speed_limits() -> None:
    gains = NominalGains()
    controller = NominalController(VEHICLE, gains=gains)
    rng = np.random.default_rng(11)
    for _ in range(200):
        state = random_state(rng)
        desired = controller.desired_velocity(state, rng.uniform(-30.0, 30.0, 3))
        assert np.linalg.norm(desired[:2]) <= gains.max_speed + 1e-12
        assert abs(desired[2]) <= gains.max_vertical_speed + 1e-12
        assert abs(desired[3]) <= gains.max_yaw_rate + 1e-12
    # Far from the goal it heads for it: the yaw-rate setpoint turns toward the goal's bearing.
    state = rollout.initial_state(VEHICLE)
    controller.reset()
    assert controller.desired_velocity(state, np.array([0.0, 10.0, 0.0]))[3] > 0.0
    controller.reset()
    assert controller.desired_velocity(state, np.array([0.0, -10.0, 0.0]))[3] < 0.0


@pytest.mark.parametrize('goal', [(3.0, 2.0), (5.0, 0.0)])
def test_a_vehicle_with_an_attitude_hold_is_flown_level(goal) -> None:
    # The BlueROV2 Heavy (1 cm metacentric height) asks for zero roll and pitch too: it reaches
    # the goal level; without the hold in its file the same controller rolls it over. 5 m
    # ahead is a 0.5 m/s cruise, whose Munk moment pitched it 56 deg under a rate loop.
    import dataclasses
    from auv_fault_recovery.core.model import AttitudeHold, dynamics, load_vehicle_config
    from auv_fault_recovery.core.sim import initial_state, simulate_step
    from repo_paths import REPO_ROOT
    heavy = load_vehicle_config(REPO_ROOT / 'config' / 'bluerov2_heavy.yaml')
    goal = np.array([*goal, 5.0])
    tilts, errors = [], []
    for vehicle in (heavy, dataclasses.replace(heavy, attitude_hold=AttitudeHold())):
        controller = NominalController(vehicle)
        assert ('roll' in controller.reachable_axes) == vehicle.attitude_hold.active
        state = initial_state(vehicle, position=(0.0, 0.0, 5.0))
        tilt = 0.0
        for _ in range(600):
            state = simulate_step(vehicle, FaultState.healthy(8), state,
                                  controller.command(state, goal), 0.05)
            euler = dynamics.quaternion_to_euler(state[dynamics.STATE_QUATERNION])
            tilt = max(tilt, float(np.degrees(np.abs(euler[:2]).max())))
        tilts.append(tilt)
        errors.append(float(np.linalg.norm(state[:2] - goal[:2])))
    assert tilts[0] < 5.0 and errors[0] < 0.01
    assert tilts[1] > 90.0
