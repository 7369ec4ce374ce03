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
One set of detector defaults on thrusters of different sizes and on asymmetric ones (#29 item 5).

The Girona 500 (90 N), the same vehicle with 40.2 N thrusters (a T200's reverse thrust), and
the bundled BlueROV2 Heavy (T200s: 51.5 N forward, 40.2 N reverse), each with 1 N of feedback
noise. The data are made the core's way: the noisy, saturated command through the exact rotor
lag, rollout.thruster_forces (each rotor direction's limit), feedback noise.
"""

from dataclasses import replace
import math
from typing import Callable

from auv_fault_recovery.core.estimation import DetectorConfig, FaultDetector, STATE_HEALTHY
from auv_fault_recovery.core.estimation.fault_detection import \
    DEFAULT_THRUST_FEEDBACK_NOISE_STD
from auv_fault_recovery.core.model import dynamics, FaultState, load_vehicle_config, \
    VehicleConfig
from auv_fault_recovery.core.sim import saturate, thruster_forces
import numpy as np
import pytest
from repo_paths import REPO_ROOT

from ..helpers import smooth_commands

DT = 0.02              # s, the mock vehicle's 50 Hz
THRUST_NOISE = 1.0     # N, the mock vehicle's thrust_noise_std
COMMAND_NOISE = 0.02   # the mock vehicle's command_noise_std
FAULT_START = 5.0      # s
# The filtered noise's standard deviation per N of feedback noise at 50 Hz and the default
# 0.1 s filter: sqrt(g / (2 - g)), g = 1 - exp(-0.2).
FILTERED = math.sqrt(-math.expm1(-0.2) / (1.0 + math.exp(-0.2)))


def with_thrust(vehicle: VehicleConfig, forward: float, reverse: float) -> VehicleConfig:
    """Return the vehicle with every thruster's limits replaced (N)."""
    return replace(vehicle, thrusters=tuple(
        replace(t, max_thrust=forward, reverse_thrust=reverse) for t in vehicle.thrusters))


@pytest.fixture(scope='module')
def bluerov2() -> VehicleConfig:
    """Return the bundled BlueROV2 Heavy: 8 T200s, 51.5 N forward and 40.2 N reverse."""
    vehicle = load_vehicle_config(REPO_ROOT / 'config' / 'bluerov2_heavy.yaml')
    assert not vehicle.symmetric_thrust   # what these tests are about
    return vehicle


@pytest.fixture(params=['90 N', '40.2 N'])
def sized(request, vehicle: VehicleConfig) -> VehicleConfig:
    """Return the Girona 500 as it is (90 N thrusters) and with 40.2 N ones."""
    return vehicle if request.param == '90 N' else with_thrust(vehicle, 40.2, 40.2)


def wandering_commands(vehicle: VehicleConfig, seed: int) -> Callable[[float], np.ndarray]:
    """Return c(t) over the whole range, through zero and long near it: where noise matters."""
    n = vehicle.thruster_count
    rng = np.random.default_rng(seed)
    omega = rng.uniform(0.05, 1.0, (2, n))
    phase = rng.uniform(0.0, 2.0 * math.pi, (2, n))

    def command(t: float) -> np.ndarray:
        waves = np.sum(np.sin(omega * t + phase), axis=0) / 2.0
        return np.clip(waves ** 3, vehicle.command_min, vehicle.command_max)
    return command


def samples(vehicle: VehicleConfig, command: Callable[[float], np.ndarray],
            fault: FaultState | None, duration: float, seed: int = 0):
    """Yield (t, command, measured thrust N) every DT; `fault` from FAULT_START on."""
    n = vehicle.thruster_count
    rng = np.random.default_rng(seed)
    rotors = np.zeros(n)
    gain = dynamics.rotor_lag_gain(DT, vehicle.thruster_time_constant)
    healthy = FaultState.healthy(n)
    for k in range(int(round(duration / DT))):
        t = k * DT
        faults = fault if fault is not None and t >= FAULT_START else healthy
        wanted = np.clip(command(t), vehicle.command_min, vehicle.command_max)
        rotors = rotors + gain * (saturate(vehicle, faults, wanted + rng.normal(
            0.0, COMMAND_NOISE, n)) - rotors)
        thrust = thruster_forces(vehicle, faults, rotors) + rng.normal(0.0, THRUST_NOISE, n)
        yield t + DT, wanted, thrust


def peak_ratio(detector: FaultDetector, data) -> tuple:
    """Feed the data; return (faults changed, peak |residual| / threshold while guarded)."""
    changed, peak = False, 0.0
    for t, c, f in data:
        changed |= detector.update(t, c, f)
        peak = max([peak] + [abs(d.residual) / d.threshold for d in detector.diagnostics()
                             if d.guard_active])
    return changed, peak


# --- The noise floor -------------------------------------------------------------------------

def test_the_floor_is_noise_sigmas_filtered_deviations_and_spares_the_girona(
        vehicle: VehicleConfig) -> None:
    """At rest, noise-free: the threshold is max(residual_threshold, 4.5 sigma_f)."""
    config = DetectorConfig()
    for forward, expected in ((90.0, config.residual_threshold),
                              (40.2, config.noise_sigmas * FILTERED / 40.2),
                              (51.5, config.noise_sigmas * FILTERED / 51.5)):
        detector = FaultDetector(with_thrust(vehicle, forward, forward))
        n = detector.thruster_count
        for k in range(1, 101):
            detector.update(k * DT, np.zeros(n), np.zeros(n))
        for d in detector.diagnostics():
            assert d.threshold == pytest.approx(expected, rel=1e-9), forward
    # On the Girona 500 the fraction is the larger: exactly the threshold it always had.
    girona = FaultDetector(vehicle)
    for k in range(1, 101):
        girona.update(k * DT, np.zeros(5), np.zeros(5))
    assert all(d.threshold == config.residual_threshold for d in girona.diagnostics())
    # 40.2 N: 4.5 x 0.32 N filtered is 1.42 N, 0.035 of max thrust, above the 0.02.
    assert 4.5 * FILTERED / 40.2 == pytest.approx(0.0353, abs=1e-4)


def test_the_noise_comes_from_the_parameter_else_the_vehicle_file_else_the_default(
        vehicle: VehicleConfig) -> None:
    small = with_thrust(vehicle, 40.2, 40.2)
    stated = replace(small, thrust_feedback_noise_std=2.0)

    def rest_threshold(detector: FaultDetector) -> float:
        for k in range(1, 101):
            detector.update(k * DT, np.zeros(5), np.zeros(5))
        return detector.diagnostics()[0].threshold

    default = FaultDetector(small)
    assert default.feedback_noise == (DEFAULT_THRUST_FEEDBACK_NOISE_STD, 'default')
    from_file = FaultDetector(stated)
    assert from_file.feedback_noise == (2.0, 'vehicle')
    assert rest_threshold(from_file) == pytest.approx(2.0 * rest_threshold(default), rel=1e-9)
    from_parameter = FaultDetector(stated, DetectorConfig(thrust_feedback_noise_std=0.5))
    assert from_parameter.feedback_noise == (0.5, 'parameter')
    # 0.5 N on 40.2 N: 4.5 sigma_f = 0.0177, under the fraction 0.02 again.
    assert rest_threshold(from_parameter) == 0.02
    # A new tuning takes effect at once; a negative value hands back to the vehicle file.
    from_parameter.config = DetectorConfig(thrust_feedback_noise_std=-1.0)
    assert from_parameter.feedback_noise == (2.0, 'vehicle')
    assert rest_threshold(from_parameter) == pytest.approx(rest_threshold(from_file), rel=1e-9)


def test_after_a_restart_the_floor_counts_the_one_raw_sample_the_filters_hold(
        vehicle: VehicleConfig) -> None:
    # The filters restart from one sample, whose noise is unfiltered: the floor starts at
    # noise_sigmas raw deviations and falls to the filtered ones as the filter averages.
    detector = FaultDetector(with_thrust(vehicle, 40.2, 40.2))
    detector.update(DT, np.zeros(5), np.zeros(5))
    assert detector.diagnostics()[0].threshold == pytest.approx(4.5 / 40.2, rel=1e-9)
    for k in range(2, 101):
        detector.update(k * DT, np.zeros(5), np.zeros(5))
    assert detector.diagnostics()[0].threshold == pytest.approx(4.5 * FILTERED / 40.2,
                                                                rel=1e-6)


def test_the_guard_is_not_opened_by_thrust_within_the_noise_floor(vehicle: VehicleConfig) -> None:
    # Unasked-for thrust of 0.033 of max (1.33 N on 40.2 N) is above the guard's 0.03 but within
    # 4.5 filtered deviations (0.035): noise could make it, so it is no evidence. 0.04 is.
    small = with_thrust(vehicle, 40.2, 40.2)
    for level, guarded in ((0.033, False), (0.040, True)):
        detector = FaultDetector(small)
        for k in range(1, 101):
            detector.update(k * DT, np.zeros(5), np.full(5, level * 40.2))
        assert all(d.guard_active == guarded for d in detector.diagnostics()), level
    # On 90 N the same fraction is 8.5 deviations: the guard's 0.03 holds as it always did.
    detector = FaultDetector(vehicle)
    for k in range(1, 101):
        detector.update(k * DT, np.zeros(5), np.full(5, 0.031 * 90.0))
    assert all(d.guard_active for d in detector.diagnostics())


# --- The same defaults on a 40 N and a 90 N thruster ---------------------------------------

def test_healthy_noise_stays_under_the_threshold_on_either_size(sized: VehicleConfig) -> None:
    """Two minutes through zero and near it: no fault, and never above the threshold."""
    changed, peak = peak_ratio(FaultDetector(sized), samples(
        sized, wandering_commands(sized, seed=5), None, 120.0, seed=5))
    assert not changed
    assert peak < 0.9, peak


def test_without_the_floor_the_40_n_noise_crosses_the_threshold(vehicle: VehicleConfig) -> None:
    # The same data as above with the fractions alone (noise_sigmas 0): on 40.2 N the filtered
    # noise is 0.0079 of max thrust, the 0.02 only 2.5 of it, and the test fails on noise.
    small = with_thrust(vehicle, 40.2, 40.2)
    detector = FaultDetector(small, DetectorConfig(noise_sigmas=0.0))
    _, peak = peak_ratio(detector, samples(small, wandering_commands(small, seed=5), None,
                                           120.0, seed=5))
    assert peak > 1.0, peak


@pytest.mark.parametrize('thruster', [0, 2, 4])
def test_a_dead_thruster_is_isolated_within_half_a_second_on_either_size(
        sized: VehicleConfig, thruster: int) -> None:
    dead = FaultState.with_dead(5, [thruster])
    detector = FaultDetector(sized)
    changes = [(t, detector.faults) for t, c, f in samples(
        sized, smooth_commands(sized, seed=thruster, low=0.3), dead, FAULT_START + 3.0,
        seed=thruster) if detector.update(t, c, f)]
    assert changes, 'the dead thruster was never reported'
    t, first = changes[0]
    assert first == dead
    assert FAULT_START < t <= FAULT_START + 0.5


# --- Asymmetric thrust -----------------------------------------------------------------------

def test_the_expected_thrust_takes_each_directions_limit(bluerov2: VehicleConfig) -> None:
    """Full reverse on a T200 is 40.2 N, not 51.5: expected, measured and residual agree."""
    n = bluerov2.thruster_count
    command = np.where(np.arange(n) % 2 == 0, 0.8, -0.8)
    data = list(samples(bluerov2, lambda t: command, None, 3.0, seed=2))
    detector = FaultDetector(bluerov2)
    for t, c, f in data:
        assert not detector.update(t, c, f)
    for i, d in enumerate(detector.diagnostics()):
        limit = 1.0 if command[i] > 0 else bluerov2.reverse_thrust[i] / bluerov2.max_thrust[i]
        assert d.expected == pytest.approx(math.copysign(0.64 * limit, command[i]), rel=1e-3)
        assert abs(d.residual) < 0.3 * d.threshold
        assert d.state == STATE_HEALTHY
    # The same data judged with the forward limit both ways: the reversing thrusters push 22 %
    # less than that expects, nearly all of the 20 % relative threshold (and the floor): a
    # loss of a few per cent more would have been reported, a real loss of 20 % not at all.
    one_limit = FaultDetector(with_thrust(bluerov2, 51.5, 51.5))
    assert np.all(bluerov2.max_thrust == 51.5) and np.all(bluerov2.reverse_thrust == 40.2)
    for t, c, f in data:
        one_limit.update(t, c, f)
    ratio = [abs(d.residual) / d.threshold for d in one_limit.diagnostics()]
    assert all(ratio[i] > 0.8 for i in range(n) if command[i] < 0), ratio
    assert all(ratio[i] < 0.3 for i in range(n) if command[i] > 0), ratio


def test_a_restart_in_reverse_starts_from_the_reverse_law(bluerov2: VehicleConfig) -> None:
    # A restart infers the rotor speed from the measured thrust: sqrt(|f| / 40.2 N) in reverse,
    # so the prediction it starts from is the measurement itself, whatever the direction.
    n = bluerov2.thruster_count
    detector = FaultDetector(bluerov2)
    thrust = np.where(np.arange(n) % 2 == 0, 30.0, -30.0)
    detector.update(1.0, np.zeros(n), thrust)
    for d in detector.diagnostics():
        assert d.residual == pytest.approx(0.0, abs=1e-12)
        assert d.measured == pytest.approx(math.copysign(30.0 / 51.5, d.measured), rel=1e-12)


def test_a_healthy_t200_through_both_directions_raises_no_fault(
        bluerov2: VehicleConfig) -> None:
    changed, peak = peak_ratio(FaultDetector(bluerov2), samples(
        bluerov2, wandering_commands(bluerov2, seed=8), None, 120.0, seed=8))
    assert not changed
    assert peak < 0.9, peak


@pytest.mark.parametrize('thruster, sign', [(1, 1.0), (2, -1.0), (5, -1.0), (6, 1.0)])
def test_a_dead_t200_is_isolated_in_either_direction(bluerov2: VehicleConfig, thruster: int,
                                                     sign: float) -> None:
    n = bluerov2.thruster_count
    dead = FaultState.with_dead(n, [thruster])
    detector = FaultDetector(bluerov2)
    changes = [(t, detector.faults) for t, c, f in samples(
        bluerov2, smooth_commands(bluerov2, seed=thruster, low=0.3, signs=np.full(n, sign)),
        dead, FAULT_START + 3.0, seed=thruster) if detector.update(t, c, f)]
    assert changes and changes[0][1] == dead
    assert changes[0][0] <= FAULT_START + 0.5


@pytest.mark.parametrize('value', [0.4, -0.4])
def test_a_t200_stuck_in_reverse_reports_its_command(bluerov2: VehicleConfig,
                                                     value: float) -> None:
    # Stuck at -0.4 the rotor pushes 0.16 x 40.2 N = 6.4 N: read with the forward limit,
    # that level would be reported as a command of -0.35.
    n = bluerov2.thruster_count
    fault = FaultState.healthy(n).with_fault(3, kind='stuck', value=value)
    detector = FaultDetector(bluerov2)
    for t, c, f in samples(bluerov2, smooth_commands(bluerov2, seed=3, low=0.6,
                                                     signs=np.ones(n)),
                           fault, FAULT_START + 8.0, seed=3):
        detector.update(t, c, f)
    assert detector.faults.kind(3) == 'stuck'
    assert detector.faults.stuck_command[3] == pytest.approx(value, abs=0.02)
    assert {i for i in range(n) if detector.faults.kind(i) != 'healthy'} == {3}


def test_the_plausible_thrust_is_twice_the_larger_limit(vehicle: VehicleConfig) -> None:
    # [COLA2]'s Girona 500 thrusters push 90 N forward and about 100 N in reverse: -190 N is
    # within twice the reverse limit. The check takes the larger limit for either sign (a
    # noisy sample near zero may land on either side), so +190 N passes too.
    stronger_reverse = with_thrust(vehicle, 90.0, 100.0)
    detector = FaultDetector(stronger_reverse)
    detector.update(0.02, np.zeros(5), [0.0, -190.0, 190.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='beyond'):
        detector.update(0.04, np.zeros(5), [0.0, -201.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='beyond'):
        FaultDetector(vehicle).update(0.02, np.zeros(5), [0.0, -190.0, 0.0, 0.0, 0.0])
