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

"""NMPC: predictions against the core model, goals reached, solve budget, async API."""

import dataclasses
import math
import threading


from auv_fault_recovery.core.control import end_shares, fly_mpc, mpc_noisy_rollouts, \
    MpcSettings, MpcSpec, NmpcController, node_weights, prediction_error, reference_flight
from auv_fault_recovery.core.control.mpc_model import ReducedModel
from auv_fault_recovery.core.model import FaultState
from auv_fault_recovery.core.sim import command_noise, hold_commands, initial_state, \
    RolloutSetup, simulate_step
import numpy as np
import pytest

from ..helpers import HEAVE_BOW, HEAVE_STERN, SURGE_PORT, SURGE_STARBOARD, SWAY

# The module docstring's bound on the prediction over the 15 s horizon (measured: 7 mm and
# 0.6 mrad at most on five cases).
PREDICTION_POSITION_M = 0.02
PREDICTION_HEADING_RAD = 0.01
# Short flights for the tests: 1 s intervals and a 1 s re-solve period make a third of the
# solves of the defaults, each on a smaller NLP.
FAST = MpcSettings(horizon_s=12.0, intervals=12, resolve_period_s=1.0)
DEPTH = 5.0


def start(vehicle) -> np.ndarray:
    """Return the state at rest at (0, 0, 5) m heading north."""
    return initial_state(vehicle, position=(0.0, 0.0, DEPTH))


def dead(vehicle, *indices) -> FaultState:
    """Return a fault state with the given thrusters dead."""
    return FaultState.with_dead(vehicle.thruster_count, list(indices))


@pytest.mark.parametrize('kind, value, goal, current', [
    ('dead', None, (3.0, 0.0), None),
    ('dead', None, (-2.0, 4.0), None),
    ('partial', 0.5, (3.0, 0.0), None),
    ('stuck', 0.3, (3.0, 0.0), None),
    ('dead', None, (3.0, 0.0), (0.0, 0.1)),
])
def test_predictions_match_the_core_model(vehicle, kind, value, goal, current) -> None:
    healthy = FaultState.healthy(vehicle.thruster_count)
    faults = healthy.with_fault(SURGE_PORT, kind=kind, value=value)
    controller = NmpcController(vehicle, faults, (*goal, DEPTH), DEPTH, current_ned=current)
    report = controller.solve(0.0, start(vehicle))
    assert report.converged and report.cold and not report.over_budget
    errors = prediction_error(controller, start(vehicle), current_ned=current)
    assert errors.shape == (controller.settings.intervals + 1, 2)
    assert errors[:, 0].max() <= PREDICTION_POSITION_M
    assert errors[:, 1].max() <= PREDICTION_HEADING_RAD
    # The prediction is not trivially at rest: it moves toward the goal.
    predicted = controller.predicted_states()
    assert np.linalg.norm(predicted[-1, :2] - goal) < 0.5 * np.linalg.norm(goal)


@pytest.mark.parametrize('faults_of, goal', [
    (lambda v: dead(v, SURGE_PORT), (3.0, 0.0)),
    (lambda v: dead(v, SURGE_PORT), (-2.0, 0.0)),          # behind the vehicle
    (lambda v: FaultState.healthy(v.thruster_count).with_fault(SURGE_PORT, kind='partial',
                                                               value=0.5), (3.0, 0.0)),
], ids=['surge_port_dead', 'goal_behind', 'partial'])
def test_reaches_the_goal_in_closed_loop(vehicle, faults_of, goal) -> None:
    faults = faults_of(vehicle)
    controller = NmpcController(vehicle, faults, (*goal, DEPTH), DEPTH, FAST)
    flight = fly_mpc(vehicle, faults, controller, start(vehicle), 25.0, 0.1, noise_std=0.02,
                     seed=1)
    assert flight.final_error_m <= 0.05
    assert math.isfinite(flight.time_to_tolerance_s)
    assert abs(flight.final_state[2] - DEPTH) <= 0.05           # the depth hold held
    assert flight.stats.solves == 25
    assert flight.states.shape == (251, vehicle.thruster_count + 13)
    # The dead thruster is never commanded.
    for index in range(vehicle.thruster_count):
        if not faults.controllable()[index]:
            assert np.all(flight.commands[:, index] == 0.0)


def test_flights_do_not_depend_on_wall_time(vehicle) -> None:
    faults = dead(vehicle, SURGE_PORT)
    runs = []
    for _ in range(2):
        controller = NmpcController(vehicle, faults, (3.0, 0.0, DEPTH), DEPTH, FAST)
        runs.append(fly_mpc(vehicle, faults, controller, start(vehicle), 4.0, 0.1,
                            noise_std=0.02, seed=3))
    np.testing.assert_array_equal(runs[0].states, runs[1].states)
    assert runs[0].stats.iterations == runs[1].stats.iterations


def test_command_flies_the_solution_the_depth_hold_and_nothing_else(vehicle) -> None:
    faults = dead(vehicle, SURGE_PORT)
    controller = NmpcController(vehicle, faults, (3.0, 0.0, DEPTH), DEPTH, FAST)
    state = start(vehicle)
    state[2] = DEPTH + 0.3                                     # below the depth to hold
    command = controller.command(0.0, state)
    assert controller.stats.solves == 1
    expected = hold_commands(vehicle, faults, state, DEPTH)
    assert command[HEAVE_BOW] == expected[HEAVE_BOW] != 0.0
    assert command[HEAVE_STERN] == expected[HEAVE_STERN]
    assert command[SURGE_PORT] == 0.0
    np.testing.assert_array_equal(command[[SURGE_STARBOARD, SWAY]],
                                  controller.solution.controls[0])
    # Within the re-solve period: no solve, the interval's command of the same solution.
    later = controller.command(0.9, state)
    assert controller.stats.solves == 1
    np.testing.assert_array_equal(later[[SURGE_STARBOARD, SWAY]],
                                  controller.solution.controls[0])
    controller.command(1.0, state)
    assert controller.stats.solves == 2
    controller.reset()
    assert controller.solution is None and controller.stats.solves == 0


def test_a_solve_over_budget_keeps_the_shifted_previous_solution(vehicle) -> None:
    faults = dead(vehicle, SURGE_PORT)
    settings = MpcSettings(horizon_s=12.0, intervals=12, resolve_period_s=1.0,
                           max_iterations=1)
    controller = NmpcController(vehicle, faults, (3.0, 0.0, DEPTH), DEPTH, settings)
    state = start(vehicle)
    first = controller.solve(0.0, state)
    assert first.converged and not first.over_budget      # the cold solve has its own budget
    kept = controller.solution
    # One second later, half a metre off the prediction: one iteration cannot converge.
    moved = np.array(state)
    moved[1] += 0.5
    controller.command(1.0, moved)
    report = controller.last_solve
    assert report.t == 1.0 and not report.converged and report.over_budget
    assert controller.solution is kept
    assert controller.stats.over_budget == 1 and controller.stats.solves == 2
    # The command is the kept solution's, shifted: its second interval at t = 1 s.
    command = controller.command(1.5, moved)
    np.testing.assert_array_equal(command[[SURGE_STARBOARD, SWAY]], kept.controls[1])
    # Once the kept plan has run out (every solve failing), zero horizontal thrust.
    assert np.all(controller.predicted_commands(settings.horizon_s, 0.1, 1.0) == 0.0)


def test_wall_clock_budget_in_the_node_mode(vehicle) -> None:
    # deterministic=False adds IPOPT's wall-time limit; a generous one changes nothing here.
    settings = MpcSettings(horizon_s=12.0, intervals=12, resolve_period_s=1.0,
                           deterministic=False, solve_budget_s=30.0,
                           cold_solve_budget_s=30.0)
    controller = NmpcController(vehicle, dead(vehicle, SURGE_PORT), (3.0, 0.0, DEPTH), DEPTH,
                                settings)
    report = controller.solve(0.0, start(vehicle))
    assert report.converged and report.wall_s > 0.0 and report.cpu_s > 0.0


def test_asynchronous_command_never_waits_for_a_solve(vehicle, monkeypatch) -> None:
    faults = dead(vehicle, SURGE_PORT)
    controller = NmpcController(vehicle, faults, (3.0, 0.0, DEPTH), DEPTH, FAST,
                                asynchronous=True)
    release = threading.Event()
    entered = threading.Event()
    run_solver = controller._run_solver

    def blocked(*args):
        entered.set()
        assert release.wait(60.0)
        return run_solver(*args)

    monkeypatch.setattr(controller, '_run_solver', blocked)
    try:
        state = start(vehicle)
        command = controller.command(0.0, state)       # hands the solve to the worker
        assert entered.wait(60.0)
        # The solve is still blocked: the command came back without it, zero horizontal thrust.
        assert controller.solving and controller.stats.solves == 0
        np.testing.assert_array_equal(command, hold_commands(vehicle, faults, state, DEPTH))
        assert not controller.request_solve(0.2, state)     # busy: queued, not started
        release.set()
        assert controller.wait_for_solve(2, timeout=60.0)
        assert controller.solution is not None and controller.solution.t == pytest.approx(0.2)
        command = controller.command(0.3, state)
        np.testing.assert_array_equal(command[[SURGE_STARBOARD, SWAY]],
                                      controller.solution.controls[0])
        assert np.any(command[[SURGE_STARBOARD, SWAY]] != 0.0)
    finally:
        release.set()
        controller.close()


def test_a_known_current_is_compensated(vehicle) -> None:
    faults = dead(vehicle, SURGE_PORT)
    water = np.array([0.0, 0.1, 0.0])
    errors = {}
    for label, estimate in (('unknown', None), ('known', water)):
        controller = NmpcController(vehicle, faults, (3.0, 0.0, DEPTH), DEPTH, FAST,
                                    current_ned=estimate)
        errors[label] = fly_mpc(vehicle, faults, controller, start(vehicle), 25.0, 0.1,
                                current_ned=water).final_error_m
    assert errors['known'] < 0.5 * errors['unknown']
    assert errors['known'] <= 0.02


@pytest.mark.parametrize('changes', [
    {'horizon_s': 0.0}, {'horizon_s': -1.0}, {'horizon_s': math.nan}, {'intervals': 0},
    {'intervals': 2.5}, {'intervals': True}, {'resolve_period_s': 0.3},
    {'resolve_period_s': 15.0}, {'model_dt_s': 0.3}, {'solve_budget_s': 0.0},
    {'max_iterations': 0}, {'cold_max_iterations': -3}, {'position_weight': -1.0},
    {'position_weight': 0.0, 'terminal_position_weight': 0.0}, {'deterministic': 1},
    {'command_weight': 'x'}, {'tolerance': math.inf},
])
def test_bad_settings_raise(changes) -> None:
    with pytest.raises(ValueError):
        MpcSettings(**changes)


def test_bad_inputs_raise(vehicle) -> None:
    faults = dead(vehicle, SURGE_PORT)
    with pytest.raises(ValueError, match='goal_xyz'):
        NmpcController(vehicle, faults, (3.0, 0.0), DEPTH, FAST)
    with pytest.raises(ValueError, match='current_ned'):
        NmpcController(vehicle, faults, (3.0, 0.0, DEPTH), DEPTH, FAST, current_ned=(1.0,))
    with pytest.raises(ValueError, match='settings'):
        NmpcController(vehicle, faults, (3.0, 0.0, DEPTH), DEPTH, settings={'horizon_s': 1})
    with pytest.raises(ValueError, match='horizontal thruster'):
        NmpcController(vehicle, dead(vehicle, SURGE_PORT, SURGE_STARBOARD, SWAY),
                       (3.0, 0.0, DEPTH), DEPTH, FAST)
    controller = NmpcController(vehicle, faults, (3.0, 0.0, DEPTH), DEPTH, FAST)
    with pytest.raises(ValueError, match='state'):
        controller.command(0.0, np.zeros(5))
    with pytest.raises(ValueError, match='asynchronous'):
        controller.request_solve(0.0, start(vehicle))
    with pytest.raises(ValueError, match='duration_s'):
        fly_mpc(vehicle, faults, controller, start(vehicle), 1.05, 0.1)


def test_the_reduced_model_is_the_core_model_on_the_horizontal_axes(vehicle) -> None:
    # One step of the numpy model against simulate_step, moving and turning, with a current.
    healthy = FaultState.healthy(vehicle.thruster_count)
    faults = healthy.with_fault(SURGE_PORT, kind='stuck', value=0.4)
    model = ReducedModel(vehicle, faults, MpcSettings())
    state = initial_state(vehicle, position=(1.0, 2.0, DEPTH), euler=(0.0, 0.0, 0.7),
                          velocity=(0.3, -0.1, 0.0, 0.0, 0.0, 0.1),
                          rotor_speeds=(0.4, 0.2, 0.0, 0.0, -0.3))
    command = np.array([0.0, 0.8, 0.0, 0.0, 0.5])
    water = np.array([0.05, -0.1, 0.0])
    z = model.step_numpy(model.reduce(state), command[list(model.driven)], water)
    expected = model.reduce(simulate_step(vehicle, faults, state, command, 0.1, water))
    np.testing.assert_allclose(z, expected, atol=2e-3)
    assert model.driven == (SURGE_STARBOARD, SWAY) and model.stuck == (SURGE_PORT,)


def test_robustness_proxy_flies_the_prediction_with_feedback(vehicle) -> None:
    faults = dead(vehicle, SURGE_PORT)
    setup = RolloutSetup(vehicle, faults, tuple(start(vehicle)), (3.0, 0.0), horizon=20.0)
    controller = NmpcController(vehicle, faults, (3.0, 0.0, DEPTH), DEPTH, FAST)
    noise = command_noise(setup, 4, 0.05, seed=0)
    result = mpc_noisy_rollouts(controller, setup, noise)
    assert result.final_state.shape == (4, vehicle.thruster_count + 13)
    errors = np.linalg.norm(result.final_state[:, :2] - np.array(setup.target), axis=1)
    assert np.all(errors <= 0.05) and np.all(np.isfinite(result.time_to_target))
    # Its reference is the solution flown on the core model: it ends near the goal.
    states, commands = reference_flight(controller, start(vehicle), setup.dt)
    assert states.shape == (121, vehicle.thruster_count + 13) and commands.shape == (120, 5)
    assert np.linalg.norm(states[-1, :2] - setup.target) <= 0.1
    with pytest.raises(ValueError, match='faults'):
        mpc_noisy_rollouts(controller, setup.with_changes(faults=dead(vehicle, SURGE_STARBOARD)),
                           noise)


def test_the_heading_may_cross_pi(vehicle) -> None:
    # Heading south, just past -pi: surge_starboard alone turns the vehicle to port (psi
    # decreasing), so the measured heading jumps from -pi to +pi while the model's does not.
    faults = dead(vehicle, SURGE_PORT)
    state = initial_state(vehicle, position=(0.0, 0.0, DEPTH), euler=(0.0, 0.0, -math.pi + 0.05))
    controller = NmpcController(vehicle, faults, (-3.0, 0.0, DEPTH), DEPTH, FAST)
    flight = fly_mpc(vehicle, faults, controller, state, 25.0, 0.1)
    yaw = np.array([controller.model.reduce(s)[2] for s in flight.states])
    assert np.any(np.abs(np.diff(yaw)) > math.pi)                 # it did cross
    assert flight.final_error_m <= 0.05
    assert flight.stats.not_converged == 0


def split(weights: np.ndarray, settings: MpcSettings) -> tuple:
    """Return (w_p, w_r, w_v) of node_weights' vector."""
    nodes = settings.intervals + 1
    return tuple(weights[i * nodes:(i + 1) * nodes] for i in range(3))


@pytest.mark.parametrize('t', [45.0, 50.0, 47.3, 59.5, 60.0])
def test_the_window_shrinks_to_the_mission_end_exactly(t) -> None:
    settings = MpcSettings()
    times = np.arange(settings.intervals + 1) * settings.interval_s
    shares = end_shares(settings, t, 60.0)
    # The nodes that bracket T: shares summing to 1 whose times average to T - t.
    assert shares.sum() == pytest.approx(1.0) and np.count_nonzero(shares) <= 2
    assert shares @ times == pytest.approx(60.0 - t, abs=1e-12)
    beyond = times > 60.0 - t + 1e-9
    for holds in (True, False):
        position, yaw, velocity = split(node_weights(settings, t, 60.0, holds), settings)
        # The end cost on them, and nothing past T.
        assert np.all(position >= settings.end_position_weight * shares)
        assert not np.any(position[beyond] - settings.end_position_weight * shares[beyond])
        if holds:   # the hold: the last 5 s before T, and the velocity at T
            hold = ~beyond & (times >= 60.0 - t - settings.hold_window_s - 1e-9)
            np.testing.assert_allclose(velocity, np.where(hold, settings.hold_velocity_weight,
                                                          0.0) +
                                       settings.end_velocity_weight * shares)
            assert not np.any(yaw[beyond])
        else:       # a vehicle that cannot stop is scored by its arrival only
            assert not np.any(velocity) and not np.any(yaw)


def test_before_the_end_is_in_sight_the_window_tracks_the_goal() -> None:
    settings = MpcSettings()
    old = dataclasses.replace(settings, formulation='tracking')
    assert not np.any(end_shares(settings, 10.0, 60.0)) and not np.any(
        end_shares(settings, 10.0, None))
    for holds in (True, False):
        position, yaw, velocity = split(node_weights(settings, 10.0, 60.0, holds), settings)
        assert position[-1] == settings.terminal_position_weight
        assert velocity[-1] == (settings.terminal_velocity_weight if holds else 0.0)
    # The formulation before #28, kept as 'tracking', ignores the mission end.
    np.testing.assert_array_equal(node_weights(old, 50.0, 60.0, False),
                                  node_weights(old, 50.0, None, True))
    np.testing.assert_array_equal(node_weights(old, 50.0, 60.0, False),
                                  node_weights(settings, 0.0, 60.0, True))


def test_the_terminal_cost_puts_the_vehicle_on_the_goal_at_the_mission_end(vehicle) -> None:
    # From rest, surge_port dead, 2 m ahead with T inside a 12 s window, on the interval grid
    # (8 s) and between two nodes (7.5 s): the plan's state at T (interpolated) is on the goal
    # and (holdable) stopped there.
    settings = MpcSettings(horizon_s=12.0, intervals=12, resolve_period_s=1.0)
    for end in (8.0, 7.5):
        controller = NmpcController(vehicle, dead(vehicle, SURGE_PORT), (2.0, 0.0, DEPTH), DEPTH,
                                    settings, mission_end_s=end)
        assert controller.holds_position
        report = controller.solve(0.0, start(vehicle))
        assert report.converged
        at_t = end_shares(settings, 0.0, end) @ controller.solution.states
        assert math.hypot(at_t[0] - 2.0, at_t[1]) < 0.05, (end, at_t[:2])
        assert np.linalg.norm(at_t[3:5]) < 0.05, (end, at_t[3:5])


def test_a_stuck_sway_thruster_is_scored_by_the_arrival_only(vehicle) -> None:
    faults = FaultState.healthy(vehicle.thruster_count).with_fault(SWAY, kind='stuck', value=0.3)
    controller = NmpcController(vehicle, faults, (3.0, 0.0, DEPTH), DEPTH, FAST,
                                mission_end_s=10.0)
    assert not controller.holds_position
    report = controller.solve(0.0, start(vehicle))
    at_t = controller.solution.states[10]
    assert report.converged and math.hypot(at_t[0] - 3.0, at_t[1]) < 0.1


def test_the_node_budget_bounds_a_solve_by_cpu_and_wall_time(vehicle) -> None:
    # The node's controller (MpcSpec.controller asynchronous) is not deterministic: IPOPT stops
    # at solve_budget_s; a budget far below one iteration's cost stops the warm solve, which
    # keeps the shifted previous solution. A flight's controller is iteration-bounded.
    spec = MpcSpec((3.0, 0.0, DEPTH), DEPTH, settings=dataclasses.replace(
        FAST, solve_budget_s=1e-5, cold_solve_budget_s=600.0), mission_end_s=30.0)
    flight = spec.controller(vehicle, dead(vehicle, SURGE_PORT))
    assert flight.settings.deterministic and flight.mission_end_s == 30.0
    node = spec.controller(vehicle, dead(vehicle, SURGE_PORT), asynchronous=True)
    try:
        assert not node.settings.deterministic
        first = node.solve(0.0, start(vehicle))         # the cold solve: its own budget
        assert first.converged and not first.over_budget
        kept = node.solution
        moved = start(vehicle)
        moved[1] += 0.5
        report = node.solve(1.0, moved)
        assert report.over_budget and not report.converged
        assert report.status in ('Maximum_CpuTime_Exceeded', 'Maximum_WallTime_Exceeded')
        assert node.solution is kept
    finally:
        node.close()


def test_a_vehicle_that_levels_is_planned_no_faster_than_it_can_stay_level() -> None:
    # The BlueROV2 Heavy (an attitude hold) with a vertical thruster dead: surge and sway
    # bounded in the NLP from the first interval on; the same vehicle without the hold in its
    # file is planned faster to the same far goal.
    import dataclasses
    from auv_fault_recovery.core.control.mpc_model import LEVEL_SPEED_LIMIT_MPS
    from auv_fault_recovery.core.model import AttitudeHold, load_vehicle_config
    from repo_paths import REPO_ROOT
    heavy = load_vehicle_config(REPO_ROOT / 'config' / 'bluerov2_heavy.yaml')
    speeds = []
    for model in (heavy, dataclasses.replace(heavy, attitude_hold=AttitudeHold())):
        controller = NmpcController(model, dead(model, 4), (0.0, 12.0, DEPTH), DEPTH, FAST)
        report = controller.solve(0.0, start(model))
        assert report.converged, report
        speeds.append(float(np.abs(controller.solution.states[1:, 3:5]).max()))
    assert speeds[0] <= LEVEL_SPEED_LIMIT_MPS + 1e-6
    assert speeds[1] > LEVEL_SPEED_LIMIT_MPS + 0.1, speeds
