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
Benchmark of the thruster fault detector (core.fault_detection) on the core simulation.

No ROS. The vehicle is core.rollout.simulate_step at the mock vehicle's defaults: 50 Hz,
command noise 0.02 (added to the command before saturation), thrust feedback noise 1 N (the
defaults of mock_vehicle_node's command_noise_std and thrust_noise_std; the vehicle file's
thrust_feedback_noise_std instead where it states one, which the detector then reads too). The
thrust law is the vehicle file's: max_thrust |s| s forward, reverse_thrust |s| s in reverse (the
core simulation's). As in the mock vehicle, the detector is given the noisy command after
saturation (what was sent to the drivers); with --unknown-command-noise it gets the command
before the noise instead (harder: the noise then shows in the residual).

(a) latency: a dead thruster, each thruster in turn at random start times, while every thruster
    is commanded smoothly between 20 % and 100 % of full scale (command 0.2 .. the command
    limit, a random sign per trial); the latency is from the fault to the first sample at which
    the detector reports exactly that thruster dead and every other healthy. A trial that is not
    isolated within --window s counts as infinitely late. The pre-fault parts of the trials are
    also watched for false alarms.
(b) false alarms: --minutes of nominal operation, the nominal controller
    (core.nominal_control) flying between random waypoints; every thruster isolation is a
    false alarm.
(c) double faults (issue #30): two thrusters fail, in the same step or --gap s apart, under the
    commands of (a): every ordered pair of thrusters at each gap, the first dead, the second
    dead, at half efficiency, inverted or stuck at 0.3 in turn. A trial isolates when, within
    --window s of the second fault, the detector names exactly the two faulty thrusters, and fails
    when any report before that names a healthy one (or the second before its fault). The latency
    is from the second fault to that report.

Prints `BENCH fdi_latency_s_p95 <s>` (target <= 0.5), `BENCH fdi_false_alarms <count>`
(target 0), `BENCH fdi_peak_residual_ratio` (the largest |residual| / threshold of a healthy
thruster in (b), guarded samples after the settling time: the false-alarm margin, < 1), `BENCH
fdi_double_fault_isolation_share` (target >= 0.95), `BENCH fdi_double_fault_latency_s_p95` and
the wall time, all on the Girona 500; then (a) and (b) on the BlueROV2 Heavy (or each
--vehicle): `BENCH fdi_latency_s_p95_bluerov2_heavy`, `BENCH fdi_false_alarms_bluerov2_heavy`
(the same targets, issue #29 item 5) and `BENCH fdi_peak_residual_ratio_bluerov2_heavy`.
"""

import argparse
import math
from pathlib import Path
import time

from auv_fault_recovery.core.control import NominalController
from auv_fault_recovery.core.estimation import DetectorConfig, FaultDetector
from auv_fault_recovery.core.model import dynamics, FaultState, load_default_vehicle, \
    load_vehicle_config, VehicleConfig
from auv_fault_recovery.core.sim import rollout
import numpy as np

DT = 0.02                 # s, mock vehicle rate_hz 50
COMMAND_NOISE = 0.02      # mock vehicle command_noise_std
THRUST_NOISE = 1.0        # N, mock vehicle thrust_noise_std (unless the vehicle file states one)
MIN_COMMAND = 0.2         # the target's "commands >= 20 % of full scale"
BUNDLED_SECOND_VEHICLE = Path(__file__).resolve().parents[1] / 'config' / 'bluerov2_heavy.yaml'


class Plant:
    """The core simulation with the mock vehicle's noise; returns what the monitor sees."""

    def __init__(self, vehicle: VehicleConfig, rng: np.random.Generator,
                 unknown_command_noise: bool, position=(0.0, 0.0, 2.0)) -> None:
        self.vehicle = vehicle
        self.rng = rng
        self.unknown_command_noise = unknown_command_noise
        self.state = rollout.initial_state(vehicle, position=position)
        self.faults = FaultState.healthy(vehicle.thruster_count)
        stated = vehicle.thrust_feedback_noise_std
        self.thrust_noise = THRUST_NOISE if stated is None else stated

    def step(self, command: np.ndarray) -> tuple:
        """Advance one step; return (command seen by the monitor, measured thrust N)."""
        n = self.vehicle.thruster_count
        noisy = command + self.rng.normal(0.0, COMMAND_NOISE, n)
        seen = command if self.unknown_command_noise else noisy
        sent = np.clip(seen, self.vehicle.command_min, self.vehicle.command_max)
        self.state = rollout.simulate_step(self.vehicle, self.faults, self.state, noisy, DT)
        thrust = rollout.thruster_forces(self.vehicle, self.faults,
                                         self.state[dynamics.STATE_ROTOR_OFFSET:])
        return sent, thrust + self.rng.normal(0.0, self.thrust_noise, n)


def command_profile(vehicle: VehicleConfig, rng: np.random.Generator):
    """Return c(t): each thruster smoothly between 0.2 and its limit, with a random sign."""
    n = vehicle.thruster_count
    sign = rng.choice([-1.0, 1.0], n)
    limit = np.where(sign > 0, vehicle.command_max, -vehicle.command_min)
    omega = rng.uniform(0.2, 2.0, n)    # rad/s: slow manoeuvres to brisk ones
    phase = rng.uniform(0.0, 2.0 * math.pi, n)

    def command(t: float) -> np.ndarray:
        level = 0.5 + 0.5 * np.sin(omega * t + phase)
        return sign * (MIN_COMMAND + (limit - MIN_COMMAND) * level)
    return command


def latency_trials(vehicle: VehicleConfig, rng: np.random.Generator, trials: int,
                   window: float, unknown_command_noise: bool,
                   config: DetectorConfig | None = None) -> tuple:
    """Return (latencies s, pre-fault false alarms, misisolations, pre-fault seconds)."""
    n = vehicle.thruster_count
    latencies, false_alarms, misisolations, watched = [], 0, 0, 0.0
    for trial in range(trials):
        dead = trial % n
        onset = rng.uniform(1.5, 4.0)
        plant = Plant(vehicle, rng, unknown_command_noise)
        detector = FaultDetector(vehicle, config)
        profile = command_profile(vehicle, rng)
        target = FaultState.with_dead(n, [dead])
        latency = math.inf
        t = 0.0
        while t < onset + window:
            if t >= onset:
                plant.faults = target
            sent, thrust = plant.step(profile(t))
            t += DT
            if detector.update(t, sent, thrust):
                if t < onset:
                    false_alarms += 1
                elif detector.faults == target:
                    latency = t - onset
                    break
                elif not detector.faults.is_healthy:
                    misisolations += 1
        watched += onset
        latencies.append(latency)
    return np.array(latencies), false_alarms, misisolations, watched


SECOND_FAULTS = (('dead', None), ('partial', 0.5), ('inverted', None), ('stuck', 0.3))


def double_fault_trials(vehicle: VehicleConfig, rng: np.random.Generator, trials: int,
                        window: float, gaps: tuple, unknown_command_noise: bool,
                        config: DetectorConfig | None = None) -> tuple:
    """Return (latencies s, trials that named a healthy thruster) of two faults, each gap."""
    n = vehicle.thruster_count
    pairs = [(a, b) for a in range(n) for b in range(n) if a != b]
    latencies, misnamed = [], 0
    for trial in range(trials):
        first, second = pairs[trial % len(pairs)]
        gap = gaps[(trial // len(pairs)) % len(gaps)]
        kind, value = SECOND_FAULTS[(trial // (len(pairs) * len(gaps))) % len(SECOND_FAULTS)]
        onset = rng.uniform(1.5, 4.0)
        plant = Plant(vehicle, rng, unknown_command_noise)
        detector = FaultDetector(vehicle, config)
        profile = command_profile(vehicle, rng)
        one = FaultState.with_dead(n, [first])
        both = one.with_fault(second, kind=kind, value=value)
        latency, t = math.inf, 0.0
        while t < onset + gap + window:
            plant.faults = both if t >= onset + gap else one if t >= onset else \
                FaultState.healthy(n)
            sent, thrust = plant.step(profile(t))
            t += DT
            if detector.update(t, sent, thrust):
                named = {i for i in range(n) if detector.faults.kind(i) != 'healthy'}
                faulty = {first, second} if t >= onset + gap else {first} if t >= onset \
                    else set()
                if not named <= faulty:
                    misnamed += 1
                    break
                if named == {first, second}:
                    latency = t - (onset + gap)
                    break
        latencies.append(latency)
    return np.array(latencies), misnamed


def nominal_run(vehicle: VehicleConfig, rng: np.random.Generator, minutes: float,
                unknown_command_noise: bool, config: DetectorConfig | None = None) -> tuple:
    """
    Return (false alarms, peak |residual| / threshold, distance flown m) over `minutes`.

    The peak is over the guarded samples of healthy thrusters: the false-alarm margin.
    """
    plant = Plant(vehicle, rng, unknown_command_noise)
    detector = FaultDetector(vehicle, config)
    controller = NominalController(vehicle)
    false_alarms, distance, peak = 0, 0.0, 0.0
    goal = None
    steps = int(round(minutes * 60.0 / DT))
    leg_steps = int(round(60.0 / DT))     # a new waypoint every simulated minute
    previous = plant.state[:3].copy()
    for k in range(steps):
        if k % leg_steps == 0:
            goal = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(1, 5)])
            controller.reset()
        before = detector.faults
        sent, thrust = plant.step(controller.command(plant.state, goal))
        if detector.update((k + 1) * DT, sent, thrust):
            after = detector.faults
            false_alarms += sum(1 for i in range(vehicle.thruster_count)
                                if before.kind(i) == 'healthy' and after.kind(i) != 'healthy')
        if (k + 1) * DT > detector.config.settle_time_s:
            peak = max([peak] + [abs(d.residual) / d.threshold for d in detector.diagnostics()
                                 if d.guard_active and d.state == 'healthy'])
        distance += float(np.linalg.norm(plant.state[:3] - previous))
        previous = plant.state[:3].copy()
    return false_alarms, peak, distance


def percentile(values: np.ndarray, q: float) -> float:
    """Return the nearest-rank q-th percentile; an infinite value stays infinite."""
    ordered = np.sort(values)
    rank = max(int(math.ceil(q / 100.0 * len(ordered))), 1)
    return float(ordered[rank - 1])


def main() -> None:
    """Run both parts and print the BENCH lines."""
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--trials', type=int, default=100, help='dead-thruster trials')
    parser.add_argument('--window', type=float, default=2.0,
                        help='s after the fault within which it must be isolated')
    parser.add_argument('--minutes', type=float, default=10.0,
                        help='simulated minutes of nominal operation')
    parser.add_argument('--double-trials', type=int, default=160,
                        help='double-fault trials (every ordered pair at each gap, then the '
                        'next kind of second fault)')
    parser.add_argument('--gap', type=float, default=2.0,
                        help='s between the two faults of half the double-fault trials (the '
                        'other half fail in the same step)')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--unknown-command-noise', action='store_true',
                        help='give the detector the command before the noise')
    parser.add_argument('--vehicle', type=Path, action='append', default=None,
                        help='a further vehicle file whose latency and false alarms are printed '
                        'with its name as suffix (default: the bundled BlueROV2 Heavy)')
    args = parser.parse_args()
    vehicle = load_default_vehicle()
    rng = np.random.default_rng(args.seed)
    start = time.perf_counter()
    latencies, pre_alarms, misisolations, watched = latency_trials(
        vehicle, rng, args.trials, args.window, args.unknown_command_noise)
    nominal_alarms, peak, distance = nominal_run(vehicle, rng, args.minutes,
                                                 args.unknown_command_noise)
    double, misnamed = double_fault_trials(vehicle, rng, args.double_trials, args.window,
                                           (0.0, args.gap), args.unknown_command_noise)
    wall = time.perf_counter() - start
    found = latencies[np.isfinite(latencies)]
    print(f'fdi: {args.trials} dead-thruster trials, {len(found)} isolated within '
          f'{args.window:g} s, {misisolations} wrong reports before the right one; latency s: '
          f'median {np.median(found):.3f}, max {np.max(found):.3f}' if len(found) else
          f'fdi: no trial isolated within {args.window:g} s')
    print(f'fdi: {pre_alarms} false alarms over {watched:.0f} s of pre-fault commands at '
          f'>= 20 % of full scale')
    print(f'fdi: {nominal_alarms} false alarms over {args.minutes:g} min of nominal flight '
          f'({distance:.0f} m between random waypoints); peak |residual| / threshold '
          f'{peak:.2f}')
    isolated = double[np.isfinite(double)]
    print(f'fdi: {args.double_trials} double-fault trials (same step and {args.gap:g} s apart): '
          f'{len(isolated)} isolated both within {args.window:g} s of the second, {misnamed} '
          f'named a healthy thruster first')
    print(f'BENCH fdi_latency_s_p95 {percentile(latencies, 95):.3f}')
    print(f'BENCH fdi_false_alarms {nominal_alarms}')
    print(f'BENCH fdi_peak_residual_ratio {peak:.2f}')
    print(f'BENCH fdi_double_fault_isolation_share {len(isolated) / len(double):.3f}')
    print(f'BENCH fdi_double_fault_latency_s_p95 {percentile(double, 95):.3f}')
    print(f'BENCH fdi_wall_s {wall:.1f}')
    others = args.vehicle if args.vehicle is not None else [BUNDLED_SECOND_VEHICLE]
    for path in others:
        other_vehicle(load_vehicle_config(path), args)


def other_vehicle(vehicle: VehicleConfig, args) -> None:
    """
    Print another vehicle's latency, false-alarm and margin figures, its name as BENCH suffix.

    The same detector defaults and the same thrust-feedback noise (the vehicle file's, else the
    mock's 1 N): 1 N is a larger share of a 40 N thruster's range than of a 90 N one's, and
    the detector raises its absolute threshold and guard to noise_sigmas filtered-noise standard
    deviations where the fractions fall short (issue #29 item 5).
    """
    rng = np.random.default_rng(args.seed)
    latencies, pre_alarms, misisolations, watched = latency_trials(
        vehicle, rng, args.trials, args.window, args.unknown_command_noise)
    alarms, peak, distance = nominal_run(vehicle, rng, args.minutes, args.unknown_command_noise)
    found = latencies[np.isfinite(latencies)]
    print(f'fdi {vehicle.name}: {args.trials} dead-thruster trials, {len(found)} isolated, '
          f'{misisolations} wrong reports first, {pre_alarms} false alarms over {watched:.0f} s '
          f'before the faults; {alarms} over {args.minutes:g} min of nominal flight '
          f'({distance:.0f} m), peak |residual| / threshold {peak:.2f}')
    print(f'BENCH fdi_latency_s_p95_{vehicle.name} {percentile(latencies, 95):.3f}')
    print(f'BENCH fdi_false_alarms_{vehicle.name} {alarms}')
    print(f'BENCH fdi_peak_residual_ratio_{vehicle.name} {peak:.2f}')


if __name__ == '__main__':
    main()
