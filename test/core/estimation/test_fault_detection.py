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
Fault detection and isolation on data from the core thruster model with sensor noise.

The data are made the way the core simulation makes them (rollout.saturate, the exact rotor lag,
rollout.thruster_forces): command noise the detector does not see, 1 N feedback noise.
"""

from dataclasses import fields, replace
import math
from typing import Callable

from auv_fault_recovery.core.estimation import CONFIG_RANGES, DetectorConfig, FaultDetector, \
    STATE_HEALTHY
from auv_fault_recovery.core.model import dynamics, FaultState, VehicleConfig
from auv_fault_recovery.core.sim import saturate, thruster_forces
import numpy as np
import pytest

from ..helpers import smooth_commands

DT = 0.02              # s, the mock vehicle's 50 Hz
THRUST_NOISE = 1.0     # N, the mock vehicle's thrust_noise_std
COMMAND_NOISE = 0.02   # the mock vehicle's command_noise_std
N = 5
FAULT_START = 5.0      # s


def wandering_commands(vehicle: VehicleConfig, seed: int) -> Callable[[float], np.ndarray]:
    """Return c(t) over the whole command range: sums of sines through zero, and steps."""
    rng = np.random.default_rng(seed)
    omega = rng.uniform(0.05, 2.0, (3, N))
    phase = rng.uniform(0.0, 2.0 * math.pi, (3, N))
    step_times = np.sort(rng.uniform(0.0, 600.0, 40))
    step_values = rng.uniform(-1.0, 1.0, (41, N))

    def command(t: float) -> np.ndarray:
        waves = np.sum(np.sin(omega * t + phase), axis=0) / 3.0
        steps = step_values[np.searchsorted(step_times, t)]
        return np.clip(0.6 * waves + 0.5 * steps, vehicle.command_min, vehicle.command_max)
    return command


def thruster_data(vehicle: VehicleConfig, command: Callable[[float], np.ndarray],
                  faults: Callable[[float], FaultState], duration: float, seed: int = 0,
                  thrust_noise: float = THRUST_NOISE, command_noise: float = COMMAND_NOISE):
    """
    Yield (t, command seen by the monitor, measured thrust N) every DT, the core's way.

    The rotors follow the noisy, saturated command (stuck rotors their stuck command) with the
    exact lag; the thrust is thruster_forces of the new rotor speeds plus sensor noise.
    """
    rng = np.random.default_rng(seed)
    rotors = np.zeros(N)
    gain = dynamics.rotor_lag_gain(DT, vehicle.thruster_time_constant)
    for k in range(int(round(duration / DT))):
        t = k * DT
        fault = faults(t)
        wanted = command(t)
        applied = saturate(vehicle, fault, wanted + rng.normal(0.0, command_noise, N))
        rotors = rotors + gain * (applied - rotors)
        thrust = thruster_forces(vehicle, fault, rotors) + rng.normal(0.0, thrust_noise, N)
        yield t + DT, np.clip(wanted, vehicle.command_min, vehicle.command_max), thrust


def run(detector: FaultDetector, samples) -> list:
    """Feed the samples; return [(t, FaultState)] at every change of the isolated faults."""
    return [(t, detector.faults) for t, c, f in samples if detector.update(t, c, f)]


def fault_from(start: float, fault: FaultState, end: float = math.inf):
    """Return faults(t): `fault` on [start, end), healthy otherwise."""
    healthy = FaultState.healthy(N)
    return lambda t: fault if start <= t < end else healthy


def flagged(faults: FaultState) -> set:
    """Return the thrusters a fault state reports as not healthy."""
    return {i for i in range(faults.thruster_count) if faults.kind(i) != 'healthy'}


# --- Configuration and input validation ---------------------------------------------------

def test_default_config_is_valid_and_ranges_cover_every_field() -> None:
    config = DetectorConfig()
    assert {f.name for f in fields(config)} == set(CONFIG_RANGES)
    for name, (low, high, description) in CONFIG_RANGES.items():
        assert low <= getattr(config, name) <= high, name
        assert description


@pytest.mark.parametrize('name', sorted(CONFIG_RANGES))
def test_config_rejects_out_of_range_values(name: str) -> None:
    low, high, _ = CONFIG_RANGES[name]
    for bad in (low - 1e-3 - abs(low), high + 1.0, math.nan, math.inf, True, 'x'):
        with pytest.raises(ValueError, match=name):
            DetectorConfig(**{name: bad})


def test_detector_rejects_a_config_of_the_wrong_type(vehicle: VehicleConfig) -> None:
    with pytest.raises(ValueError, match='DetectorConfig'):
        FaultDetector(vehicle, {'residual_threshold': 0.1})
    detector = FaultDetector(vehicle)
    with pytest.raises(ValueError, match='DetectorConfig'):
        detector.config = None


@pytest.mark.parametrize('command, measured, match', [
    ([0.0] * 4, [0.0] * 5, 'command'),
    ([0.0] * 5, [0.0] * 6, 'measured'),
    ([0.0, math.nan, 0.0, 0.0, 0.0], [0.0] * 5, 'finite'),
    ([0.0] * 5, [0.0, 0.0, math.inf, 0.0, 0.0], 'finite'),
    ([0.0] * 5, [0.0, 1e300, 0.0, 0.0, 0.0], 'beyond'),
    ([0.0] * 5, [0.0, 0.0, 0.0, -181.0, 0.0], 'beyond'),     # 2 x 90 N, the max thrust
])
def test_malformed_samples_raise_and_change_nothing(vehicle: VehicleConfig, command,
                                                    measured, match: str) -> None:
    detector = FaultDetector(vehicle)
    detector.update(0.0, [0.5] * 5, [22.5] * 5)
    with pytest.raises(ValueError, match=match):
        detector.update(0.02, command, measured)
    assert detector.time == 0.0
    with pytest.raises(ValueError, match='time'):
        detector.update(math.nan, [0.5] * 5, [22.5] * 5)
    assert detector.faults.is_healthy


# --- Detection, isolation and estimation ---------------------------------------------------

@pytest.mark.parametrize('thruster', range(N))
def test_dead_thruster_isolated_within_half_a_second(vehicle: VehicleConfig,
                                                     thruster: int) -> None:
    """Commands at >= 20 % of full scale: exactly that thruster, reported dead, in <= 0.5 s."""
    dead = FaultState.with_dead(N, [thruster])
    detector = FaultDetector(vehicle)
    changes = run(detector, thruster_data(
        vehicle, smooth_commands(vehicle, seed=thruster, low=0.2),
        fault_from(FAULT_START, dead), FAULT_START + 3.0, seed=thruster))
    assert changes, 'the dead thruster was never reported'
    t, first = changes[0]
    assert first == dead
    assert FAULT_START < t <= FAULT_START + 0.5
    assert detector.faults == dead


@pytest.mark.parametrize('thruster', range(N))
@pytest.mark.parametrize('kind, value', [('partial', 0.5), ('inverted', None),
                                         ('stuck', 0.4), ('stuck', -0.3)])
def test_each_fault_kind_isolated_and_estimated(vehicle: VehicleConfig, thruster: int,
                                                kind: str, value: float | None) -> None:
    fault = FaultState.healthy(N).with_fault(thruster, kind=kind, value=value)
    detector = FaultDetector(vehicle)
    changes = run(detector, thruster_data(
        vehicle, smooth_commands(vehicle, seed=10 + thruster), fault_from(FAULT_START, fault),
        FAULT_START + 8.0, seed=thruster))
    assert changes, f'the {kind} thruster was never reported'
    assert all(flagged(state) == {thruster} for _, state in changes)
    if kind != 'stuck':   # a rotor stuck near its command shows only once the command moves
        assert changes[0][0] <= FAULT_START + 0.5
        # Isolation takes the better of the two scaled models at once, not 'dead' first.
        assert changes[0][1].kind(thruster) == kind
    final = detector.faults
    assert final.kind(thruster) == kind
    if kind == 'partial':
        assert final.efficiency[thruster] == pytest.approx(value, abs=0.1)
    elif kind == 'stuck':
        assert final.stuck_command[thruster] == pytest.approx(value, abs=0.1)
    else:
        assert final.efficiency[thruster] == pytest.approx(1.0, abs=0.1)
    diagnostics = detector.diagnostics()[thruster]
    assert diagnostics.state == 'faulty'
    # The diagnostics' residual is their measured minus expected thrust (filtered, N).
    assert diagnostics.residual == pytest.approx(diagnostics.measured - diagnostics.expected,
                                                 abs=1e-12)


@pytest.mark.parametrize('value, seed', [(0.3, 1), (0.3, 2), (0.5, 1), (-0.3, 0), (-0.3, 1),
                                         (-0.3, 2)])
def test_the_first_stuck_report_is_the_settled_rotor_not_its_spin_down(
        vehicle: VehicleConfig, value: float, seed: int) -> None:
    # Commanded at 0.6 to 1, the rotor spins down to its stuck speed with the rotor lag; a
    # value from those samples was 0.04 to 0.05 off (0.343 for 0.3), and a recovery flies on
    # it. Those samples, and a failure's first ones in the noise variance, also kept -0.3 from
    # being told from dead and inverted for 5 to 6.5 s.
    thruster = seed % 2
    fault = FaultState.healthy(N).with_fault(thruster, kind='stuck', value=value)
    detector = FaultDetector(vehicle)
    changes = run(detector, thruster_data(
        vehicle, smooth_commands(vehicle, seed=10 + seed, low=0.6, signs=np.ones(N)),
        fault_from(FAULT_START, fault), FAULT_START + 8.0, seed=seed))
    stuck = [(t, state.stuck_command[thruster]) for t, state in changes
             if state.kind(thruster) == 'stuck']
    assert stuck, 'never reported stuck'
    first_t, first_value = stuck[0]
    assert first_value == pytest.approx(value, abs=0.02)
    assert first_t <= FAULT_START + 2.5


@pytest.mark.parametrize('value', [0.3, 0.5])
def test_a_long_persistence_reports_the_settled_stuck_command_first(
        vehicle: VehicleConfig, value: float) -> None:
    # persistence_s of 3 s outlasts the rotor's spin-down (SETTLED_TIME_CONSTANTS lags): the
    # first report is already stuck, with its command, not partial first.
    fault = FaultState.healthy(N).with_fault(1, kind='stuck', value=value)
    detector = FaultDetector(vehicle, DetectorConfig(persistence_s=3.0))
    changes = run(detector, thruster_data(
        vehicle, smooth_commands(vehicle, seed=11, low=0.6, signs=np.ones(N)),
        fault_from(FAULT_START, fault), FAULT_START + 8.0, seed=1))
    assert changes, 'never reported'
    first_t, first = changes[0]
    assert flagged(first) == {1} and first.kind(1) == 'stuck'
    assert first.stuck_command[1] == pytest.approx(value, abs=0.02)
    assert FAULT_START + 3.0 <= first_t <= FAULT_START + 5.0


def test_stuck_thruster_found_while_commanded_nothing(vehicle: VehicleConfig) -> None:
    """Thrust nobody asked for is evidence too: the guard looks at the measured thrust."""
    stuck = FaultState.healthy(N).with_fault(2, kind='stuck', value=0.5)
    detector = FaultDetector(vehicle)
    run(detector, thruster_data(vehicle, lambda t: np.zeros(N), fault_from(FAULT_START, stuck),
                                FAULT_START + 3.0))
    assert flagged(detector.faults) == {2}
    assert detector.faults.stuck_command[2] == pytest.approx(0.5, abs=0.1)


@pytest.mark.parametrize('thruster, seed', [(4, 3), (2, 1)])
def test_a_stuck_command_first_reported_off_is_refined(vehicle: VehicleConfig, thruster: int,
                                                       seed: int) -> None:
    # These runs' first stuck reports are 0.010 and 0.008 off 0.3 (0.29, the noise of a short
    # estimate). The stuck thrust acts all the time, so the finer stuck_update_tolerance
    # republishes the estimate as it settles; update_tolerance alone (0.1) kept the first one.
    fault = FaultState.healthy(N).with_fault(thruster, kind='stuck', value=0.3)

    def stuck_reports(config: DetectorConfig) -> list:
        changes = run(FaultDetector(vehicle, config), thruster_data(
            vehicle, lambda t: np.zeros(N), fault_from(FAULT_START, fault), FAULT_START + 20.0,
            seed=seed))
        return [state.stuck_command[thruster] for _, state in changes
                if state.kind(thruster) == 'stuck']

    refined = stuck_reports(DetectorConfig())
    coarse = stuck_reports(DetectorConfig(stuck_update_tolerance=0.1))
    assert len(coarse) == 1 and abs(coarse[0] - 0.3) > 0.007
    assert refined[0] == coarse[0] and len(refined) >= 2
    assert refined[-1] == pytest.approx(0.3, abs=0.003)


def test_two_dead_thrusters_isolated_together(vehicle: VehicleConfig) -> None:
    dead = FaultState.with_dead(N, [0, 3])
    detector = FaultDetector(vehicle)
    run(detector, thruster_data(vehicle, smooth_commands(vehicle, seed=4),
                                fault_from(FAULT_START, dead), FAULT_START + 3.0))
    assert detector.faults == dead


# --- No false alarms -------------------------------------------------------------------------

def test_no_false_alarm_over_ten_minutes_of_noisy_nominal_data(vehicle: VehicleConfig) -> None:
    """The whole command range, zero crossings and steps; noise the detector cannot see."""
    detector = FaultDetector(vehicle)
    changes = run(detector, thruster_data(vehicle, wandering_commands(vehicle, seed=3),
                                          lambda t: FaultState.healthy(N), 600.0, seed=3))
    assert changes == []
    assert detector.faults.is_healthy
    assert all(d.state == STATE_HEALTHY for d in detector.diagnostics())


def test_irregular_and_dropped_samples(vehicle: VehicleConfig) -> None:
    """Jittered times, a third of the samples lost: no false alarm, a dead thruster found."""
    rng = np.random.default_rng(7)
    dead = FaultState.with_dead(N, [1])

    def degraded(samples):
        for t, c, f in samples:
            if rng.random() > 1.0 / 3.0:
                yield t + rng.uniform(-0.005, 0.005), c, f

    detector = FaultDetector(vehicle)
    nominal = run(detector, degraded(thruster_data(
        vehicle, wandering_commands(vehicle, seed=5), lambda t: FaultState.healthy(N), 300.0,
        seed=5)))
    assert nominal == []
    detector = FaultDetector(vehicle)
    changes = run(detector, degraded(thruster_data(
        vehicle, smooth_commands(vehicle, seed=6, low=0.2), fault_from(FAULT_START, dead),
        FAULT_START + 3.0, seed=6)))
    assert changes and changes[0][1] == dead
    assert changes[0][0] <= FAULT_START + 0.5


def test_model_mismatch_within_the_relative_threshold_is_no_fault(
        vehicle: VehicleConfig) -> None:
    """Real thrusters 10 % weaker than the model the detector predicts with."""
    weaker = replace(vehicle, thrusters=tuple(replace(t, max_thrust=0.9 * t.max_thrust)
                                              for t in vehicle.thrusters))
    detector = FaultDetector(vehicle)
    changes = run(detector, thruster_data(weaker, wandering_commands(vehicle, seed=8),
                                          lambda t: FaultState.healthy(N), 120.0, seed=8))
    assert changes == []


# --- Guard, hold and clearing ----------------------------------------------------------------

def test_low_command_guard_holds_the_evidence(vehicle: VehicleConfig) -> None:
    """Barely commanded: no blame; then commanded: isolated; then idle: the fault is kept."""
    dead = FaultState.with_dead(N, [0])
    low = np.array([0.1, 0.5, 0.5, 0.5, 0.3])        # thrust 1 % of max on thruster 0
    high = np.array([0.6, 0.5, 0.5, 0.5, 0.3])
    idle = np.array([0.0, 0.5, 0.5, 0.5, 0.3])
    detector = FaultDetector(vehicle)
    config = detector.config
    assert 0.1 ** 2 < config.guard

    def phases(t: float) -> np.ndarray:
        return low if t < 30.0 else high if t < 33.0 else idle

    samples = list(thruster_data(vehicle, phases, fault_from(1.0, dead), 63.0))
    low_part = [s for s in samples if s[0] <= 30.0]
    high_part = [s for s in samples if 30.0 < s[0] <= 33.0]
    assert run(detector, low_part) == []
    assert not detector.diagnostics()[0].guard_active
    changes = run(detector, high_part)
    assert [state for _, state in changes] == [dead]
    assert changes[0][0] <= 30.5
    assert run(detector, [s for s in samples if s[0] > 33.0]) == []
    assert detector.faults == dead
    assert detector.diagnostics()[0].state == 'faulty'


@pytest.mark.parametrize('kind, value', [('dead', None), ('partial', 0.5), ('inverted', None)])
def test_a_recovered_thruster_clears_its_fault(vehicle: VehicleConfig, kind: str,
                                               value: float | None) -> None:
    # The healthy model must beat the published fault with its published value (each kind's
    # own gain: 0, the efficiency, minus the efficiency).
    fault = FaultState.healthy(N).with_fault(4, kind=kind, value=value)
    detector = FaultDetector(vehicle)
    changes = run(detector, thruster_data(vehicle, smooth_commands(vehicle, seed=9),
                                          fault_from(FAULT_START, fault, end=10.0), 15.0))
    assert [state.kind(4) for _, state in changes] == [kind, 'healthy']
    assert changes[-1][1] == FaultState.healthy(N)
    cleared_at = changes[1][0]
    assert 10.0 + detector.config.clear_time_s <= cleared_at <= 12.5
    assert detector.diagnostics()[4].state == STATE_HEALTHY


# --- Restarts and reconfiguration -------------------------------------------------------------

def test_gaps_and_time_going_back_restart_without_false_alarm(vehicle: VehicleConfig) -> None:
    detector = FaultDetector(vehicle)
    samples = list(thruster_data(vehicle, smooth_commands(vehicle, seed=11),
                                 lambda t: FaultState.healthy(N), 20.0))
    assert run(detector, samples[:300]) == []
    t, c, f = samples[300]
    assert not detector.update(samples[299][0], c, f)      # same time: ignored
    assert run(detector, [(t + 5.0, c, f) for t, c, f in samples[300:600]]) == []   # a gap
    assert detector.restarts == 1
    assert run(detector, samples[600:]) == []               # back in time (a sim restart)
    assert detector.restarts == 2
    assert detector.faults.is_healthy


def test_reordered_and_duplicated_samples_are_dropped_without_a_restart(
        vehicle: VehicleConfig) -> None:
    """Every 5th pair swapped, every 7th sample twice: no restart, the fault found in time."""
    dead = FaultState.with_dead(N, [1])
    samples = list(thruster_data(vehicle, smooth_commands(vehicle, seed=14),
                                 fault_from(FAULT_START, dead), FAULT_START + 3.0, seed=14))
    for k in range(0, len(samples) - 1, 5):
        samples[k], samples[k + 1] = samples[k + 1], samples[k]
    arrivals = [s for k, s in enumerate(samples) for _ in range(2 if k % 7 == 0 else 1)]
    detector = FaultDetector(vehicle)
    changes = run(detector, arrivals)
    assert detector.restarts == 0
    # Each swap drops its late sample, each copy one arrival (a late one's copy is late too).
    swaps = len(range(0, len(samples) - 1, 5))
    assert detector.out_of_order >= swaps and detector.duplicates > 0
    assert detector.out_of_order + detector.duplicates == len(arrivals) - len(samples) + swaps
    assert [state for _, state in changes] == [dead]
    assert FAULT_START < changes[0][0] <= FAULT_START + 0.5


def test_a_late_sample_beyond_max_gap_is_a_new_time_base(vehicle: VehicleConfig) -> None:
    """Far back in time is a restarted time source, not a reordering: the prediction restarts."""
    detector = FaultDetector(vehicle)
    samples = list(thruster_data(vehicle, smooth_commands(vehicle, seed=15),
                                 lambda t: FaultState.healthy(N), 4.0))
    assert run(detector, samples) == []
    t, c, f = samples[0]
    assert not detector.update(samples[-1][0] - detector.config.max_gap_s * 0.5, c, f)
    assert detector.out_of_order == 1 and detector.restarts == 0
    assert not detector.update(samples[-1][0] - detector.config.max_gap_s * 2.0, c, f)
    assert detector.restarts == 1 and detector.time < samples[-1][0]


def test_time_since_evidence_grows_only_for_an_unused_thruster(vehicle: VehicleConfig) -> None:
    """The sway thruster, never commanded, has had no evidence since the first sample."""
    command = np.array([0.5, 0.5, 0.4, 0.4, 0.0])
    samples = list(thruster_data(vehicle, lambda t: command, lambda t: FaultState.healthy(N),
                                 12.0, command_noise=0.0))
    detector = FaultDetector(vehicle)
    assert math.isnan(detector.diagnostics()[4].since_evidence_s)
    assert run(detector, samples) == []
    diagnostics = detector.diagnostics()
    first, last = samples[0][0], samples[-1][0]
    assert diagnostics[4].since_evidence_s == pytest.approx(last - first)
    assert all(d.since_evidence_s == 0.0 for d in diagnostics[:4])
    # Then a gap (restart): no evidence while the prediction settles, and the gap counts.
    gap = detector.config.max_gap_s * 4.0
    later = [(t + last + gap, c, f) for t, c, f in samples[:10]]
    run(detector, later)
    assert detector.restarts == 1
    assert detector.diagnostics()[0].since_evidence_s == pytest.approx(later[-1][0] - last)


def test_new_config_keeps_the_faults_found(vehicle: VehicleConfig) -> None:
    dead = FaultState.with_dead(N, [2])
    detector = FaultDetector(vehicle)
    run(detector, thruster_data(vehicle, smooth_commands(vehicle, seed=12),
                                fault_from(FAULT_START, dead), 7.0))
    assert detector.faults == dead
    detector.config = replace(detector.config, residual_threshold=0.05)
    assert detector.config.residual_threshold == 0.05
    assert detector.faults == dead
    detector.reset()
    assert detector.faults.is_healthy and detector.time is None


def test_diagnostics_one_per_thruster(vehicle: VehicleConfig) -> None:
    detector = FaultDetector(vehicle)
    dead = FaultState.with_dead(N, [3])
    run(detector, thruster_data(vehicle, smooth_commands(vehicle, seed=13),
                                fault_from(FAULT_START, dead), 7.0))
    diagnostics = detector.diagnostics()
    assert [d.name for d in diagnostics] == list(vehicle.thruster_names)
    assert [d.kind for d in diagnostics] == ['healthy'] * 3 + ['dead', 'healthy']
    bad = diagnostics[3]
    assert bad.state == 'faulty' and bad.efficiency == 0.0
    assert abs(bad.residual) > bad.threshold
    assert all(abs(d.residual) < d.threshold for i, d in enumerate(diagnostics) if i != 3)
