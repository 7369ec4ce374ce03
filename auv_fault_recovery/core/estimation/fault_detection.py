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
Thruster fault detection and isolation: commanded against measured thrust, per thruster.

Each sample (t_k, c_k, f_k) carries the commands c_k (normalised, after saturation) applied over
(t_{k-1}, t_k] and the thrusts f_k (N) measured at t_k, the order of a simulation step. Per
thruster, with thrusts normalised by the thruster's max (forward) thrust F (PX4's motor-failure
detector compares ESC current with the current the throttle should draw in the same spirit,
shared/REFERENCE.md):

  1. prediction of the healthy rotor with the core's model: s_k = s_{k-1} + g (c_k - s_{k-1}),
     g = 1 - exp(-dt / tau) (dynamics.rotor_lag_gain), expected thrust e_k = |s_k| s_k, times
     R / F for s_k < 0 (R the reverse thrust: a propeller pushes less in reverse);
  2. the expected and measured (m_k = f_k / F) thrusts are low-passed (first order, time constant
     `filter_time_constant_s`, exact for any dt); the filtered residual is r = m_bar - e_bar;
  3. guard: evidence is updated only while max(|e_bar|, |m_bar|) >= max(`guard`, N)
     (commanded enough, or producing thrust nobody asked for); otherwise it is held, neither
     grown nor reset;
  4. test: |r| > max(`residual_threshold`, N) + `relative_threshold` |e_bar| +
     `timing_tolerance_s` |de/dt|_bar. The absolute part sees a dead thruster at low command;
     the relative part tolerates thrust-model mismatch, which grows with the thrust; the last
     tolerates commands and feedback paired a sample off in time (a residual of about
     delta |de/dt|). The noise floor N = `noise_sigmas` sigma_f keeps the absolute part and
     the guard above the filtered feedback noise: sigma_f = (sigma / F) sqrt(v), sigma the
     thrust-feedback noise (N; `thrust_feedback_noise_std`, else the vehicle file's, else
     DEFAULT_THRUST_FEEDBACK_NOISE_STD) and v the filter's variance gain on white noise,
     v_k = (1 - g_f)^2 v_{k-1} + g_f^2 with the filter's gain g_f (1 at a restart, when the
     filters hold one raw sample; g_f / (2 - g_f) = 0.0997 at 50 Hz and 0.1 s). The fractions
     were tuned on the Girona 500, where 1 N on 90 N gives sigma_f = 0.0035: 0.02 is 5.7
     sigma_f and the guard 8.5, above the floor 4.5 sigma_f = 0.016, which changes nothing
     there. On a T200 (51.5 N) the same 1 N gives sigma_f = 0.0061: 0.02 is 3.3 sigma_f, and in
     bench_fdi's nominal flight a healthy thruster's residual reached 0.96 of its threshold.
     The floor raises the absolute part to 0.028 (1.42 N), and that peak to 0.72; the price:
     a dead T200 held at reverse command 0.2 (1.61 N, 1.29 N of it above the relative part)
     is isolated only once |c| >= 0.21 (bench_fdi's latency p95 0.29 -> 0.44 s);
  5. persistence: a thruster is isolated (faulty) once the test has failed for `persistence_s`
     of guarded time; one that passes the test before that is healthy again;
  6. estimation, from the raw samples since the test first failed (exponential forgetting with
     time constant `estimation_window_s`), by least squares with a BIC penalty among dead
     (m = 0), partial (m = k e, 0 < k < 1), inverted (m = -k e) and stuck (m = b whatever the
     command: stuck at command sign(b) sqrt(|b| / T), T = 1 for b >= 0, R / F below, b the
     level of the samples taken once the rotor has settled, and reported only once there are
     such samples). At isolation the
     report is dead unless a scaled model, and then stuck, is decisively better
     (DECISIVE_BIC); afterwards the report changes kind on decisive evidence, or value by more
     than `update_tolerance` (a stuck command: `stuck_update_tolerance`), once the change has
     been selected for `persistence_s`;
  7. clearing: a faulty thruster whose residual stays below `clear_fraction` times the threshold
     for `clear_time_s` of guarded time (hysteresis in level and time), and which the healthy
     model then explains decisively better than the published fault, is healthy again.

Time is the stamp of each sample, so samples that arrive in a burst are still timed as they were
taken. The first sample, one more than `max_gap_s` after the last one, and one more than
`max_gap_s` before it (the time source restarted) restart the prediction from the rotor speeds
the measured thrusts imply, and no evidence is taken for `settle_time_s`. A sample at the time
of the last one (a duplicate) or up to `max_gap_s` before it (out of order: the prediction has
already moved past it) is dropped and counted (`duplicates`, `out_of_order`).

Evidence is what the test can see: a guarded sample after the settling time. A thruster that is
barely commanded and produces nothing gives none, whatever its health; `since_evidence_s` of its
diagnostics says for how long (since the first sample if it never gave any), so that a monitor
can report it as not verified instead of healthy.

The module is longer than 600 lines because the seven steps above share one per-thruster state
(the filters, the evidence sums, the candidate report) that FaultDetector updates sample by
sample; split across modules, the algorithm this docstring states would no longer read in one.
"""

from dataclasses import dataclass, fields
import math
import numbers
from typing import Sequence

from auv_fault_recovery.core.model import dynamics, FaultState, VehicleConfig
import numpy as np

# N: the thrust-feedback noise when neither the parameter nor the vehicle file states one; the
# mock vehicle's thrust_noise_std default, on which the fractions were tuned.
DEFAULT_THRUST_FEEDBACK_NOISE_STD = 1.0

STATE_HEALTHY = 'healthy'
STATE_SUSPECT = 'suspect'
STATE_FAULTY = 'faulty'
STATE_CLEARING = 'clearing'
DETECTOR_STATES = (STATE_HEALTHY, STATE_SUSPECT, STATE_FAULTY, STATE_CLEARING)

_NOISE_FLOOR = 1e-3   # normalised thrust; keeps the BIC penalty > 0 on noise-free data
# A measured thrust beyond this many times the thruster's larger limit (forward or reverse) is
# no measurement: one such sample would hold the low-passed residual over any threshold for many
# time constants.
PLAUSIBLE_THRUST_FACTOR = 2.0
# A published fault kind gives way to another only when the other's BIC is better by this
# many noise variances: "very strong" evidence on Kass and Raftery's scale (JASA 1995).
DECISIVE_BIC = 10.0
# A stuck rotor spins down (or up) to its stuck speed with the rotor lag. Those samples fit no
# fault model: they pull the stuck level toward the speed the rotor had, and they inflate the
# fits' noise variance, in whose units every BIC margin is counted. So the fits use the
# samples taken this many rotor time constants after the test first failed (4: the transient
# is down to e^-4 < 2 %) once there are SETTLED_MIN_SAMPLES of them (weighted; 5 at 50 Hz, with
# 1 N of noise on 90 N their mean is within 0.005 of max thrust), all samples before; and a
# stuck fault is reported only from then on. Measured with test_fault_detection.py's data (a
# thruster commanded at 0.6 to 1 that sticks): with all samples, the first stuck report said
# 0.336 to 0.343 for 0.3, 0.52 for 0.5 and -0.246 for -0.3, and -0.3 was first reported dead,
# then inverted, dead and inverted again for 5 to 6.5 s (the fits' variance stayed at 2e-3,
# 17 times the noise's, for seconds).
SETTLED_TIME_CONSTANTS = 4.0
SETTLED_MIN_SAMPLES = 5.0

# name: (minimum, maximum, description); the bounds are inclusive.
CONFIG_RANGES = {
    'residual_threshold': (1e-4, 1.0, 'absolute part of the residual threshold, fraction of '
                           'max thrust'),
    'relative_threshold': (0.0, 0.99, 'relative part of the residual threshold, fraction of '
                           'the expected thrust'),
    'persistence_s': (0.0, 10.0, 'guarded time the residual test must fail before a '
                      'thruster is isolated, s'),
    'filter_time_constant_s': (1e-3, 10.0, 'time constant of the residual low-pass filter, s'),
    'guard': (0.0, 0.99, 'evidence is updated only while the expected or measured thrust is '
              'at least this fraction of max thrust'),
    'clear_time_s': (0.0, 600.0, 'guarded time the residual must stay low before a fault '
                     'clears, s'),
    'clear_fraction': (0.01, 1.0, 'a fault clears below this fraction of the detection '
                       'threshold'),
    'timing_tolerance_s': (0.0, 1.0, 'uncertainty of the pairing of commands and feedback in '
                           'time; the threshold grows by it times the rate of change of the '
                           'expected thrust, s'),
    'max_gap_s': (1e-3, 60.0, 'samples further apart restart the prediction, s'),
    'settle_time_s': (0.0, 60.0, 'no evidence is taken for this long after a (re)start of the '
                      'prediction, s'),
    'estimation_window_s': (0.01, 600.0, 'forgetting time constant of the fault estimate, s'),
    'update_tolerance': (0.0, 1.0, 'change of an estimated efficiency that republishes the '
                         'fault; a partial or inverted efficiency below it is reported dead'),
    'stuck_update_tolerance': (0.0, 1.0, 'change of an estimated stuck command that republishes '
                               'a stuck fault'),
    'thrust_feedback_noise_std': (-1.0, 1000.0, 'standard deviation of the thrust feedback, N; '
                                  'negative: as the vehicle file states, else '
                                  f'{DEFAULT_THRUST_FEEDBACK_NOISE_STD:g} N'),
    'noise_sigmas': (0.0, 20.0, 'the absolute threshold and the guard are at least this many '
                     'standard deviations of the low-passed thrust-feedback noise; 0: no floor'),
}


@dataclass(frozen=True)
class DetectorConfig:
    """
    Tuning of the detector; every threshold is a fraction of the thruster's max thrust.

    Except two: thrust_feedback_noise_std, N (negative: the vehicle file's, else
    DEFAULT_THRUST_FEEDBACK_NOISE_STD), and noise_sigmas, the floor of the absolute threshold
    and the guard in standard deviations of that noise once low-passed (steps 3 and 4 of the
    module docstring): so that the same defaults hold on a 51.5 N and a 90 N thruster.
    The defaults are tuned with bench/bench_fdi.py (50 Hz samples, 1 N feedback noise, command
    noise 0.02) and repeated, with their reasons, in config/fault_monitor.yaml.
    """

    residual_threshold: float = 0.02
    relative_threshold: float = 0.2
    persistence_s: float = 0.1
    filter_time_constant_s: float = 0.1
    guard: float = 0.03
    clear_time_s: float = 1.0
    clear_fraction: float = 0.5
    timing_tolerance_s: float = 0.04
    max_gap_s: float = 0.5
    settle_time_s: float = 0.6
    estimation_window_s: float = 2.0
    update_tolerance: float = 0.1
    stuck_update_tolerance: float = 0.005
    thrust_feedback_noise_std: float = -1.0
    noise_sigmas: float = 4.5

    def __post_init__(self) -> None:
        """Check every field is a finite number in its range; raise ValueError otherwise."""
        for item in fields(self):
            value = getattr(self, item.name)
            low, high, _ = CONFIG_RANGES[item.name]
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ValueError(f'{item.name} must be a number, got {value!r}')
            if not (math.isfinite(value) and low <= value <= high):
                raise ValueError(f'{item.name} must be in [{low}, {high}], got {value!r}')
            object.__setattr__(self, item.name, float(value))


@dataclass(frozen=True)
class ThrusterDiagnostics:
    """What the detector knows about one thruster, for diagnostics."""

    name: str
    state: str               # one of DETECTOR_STATES
    kind: str                # published fault kind (faults.FAULT_KINDS)
    residual: float          # filtered residual, fraction of max thrust
    threshold: float         # detection threshold at the present expected thrust
    expected: float          # filtered expected thrust, fraction of max thrust
    measured: float          # filtered measured thrust, fraction of max thrust
    guard_active: bool
    evidence_s: float        # guarded time in the present suspect / clearing phase
    efficiency: float        # published efficiency
    stuck_command: float     # published stuck command, NaN when not stuck
    inverted: bool
    estimated_kind: str      # latest estimate while suspect or faulty, else 'healthy'
    estimated_value: float   # its efficiency (dead, partial, inverted) or stuck command
    since_evidence_s: float  # sample time since its last evidence (or the first sample), s


@dataclass
class _Estimate:
    kind: str
    value: float     # efficiency (dead 0, partial k, inverted |k|) or the stuck command


class _Sums:
    """Exponentially weighted sums of (expected, measured) for the least-squares fits."""

    def __init__(self) -> None:
        self.w = self.se = self.sm = self.see = self.smm = self.sme = 0.0

    def add(self, expected: float, measured: float, decay: float) -> None:
        self.w = decay * self.w + 1.0
        self.se = decay * self.se + expected
        self.sm = decay * self.sm + measured
        self.see = decay * self.see + expected * expected
        self.smm = decay * self.smm + measured * measured
        self.sme = decay * self.sme + measured * expected

    def decay(self, decay: float) -> None:
        self.w, self.se, self.sm = decay * self.w, decay * self.se, decay * self.sm
        self.see, self.smm, self.sme = decay * self.see, decay * self.smm, decay * self.sme

    def rss_scaled(self, gain: float) -> float:
        """Return the weighted sum of (m - gain e)^2."""
        return max(self.smm - 2.0 * gain * self.sme + gain * gain * self.see, 0.0)

    def rss_constant(self, level: float) -> float:
        """Return the weighted sum of (m - level)^2."""
        return max(self.smm - 2.0 * level * self.sm + level * level * self.w, 0.0)

    def fits(self, thrust_low: float, thrust_high: float, command_low: float,
             command_high: float, noise_variance: float, reverse_ratio: float) -> tuple:
        """
        Return ({kind: (BIC score in RSS units, value)}, noise variance) of the fault models.

        dead: m = 0; partial: m = k e, 0 <= k <= 0.99; inverted: m = -k e, 0 <= k <= 1;
        stuck: m = b, a constant thrust within the thruster's range (a negative b is
        reverse_ratio |s| s: reverse over forward thrust). Each fitted model pays
        sigma^2 ln(N) for its parameter (BIC), stuck twice: where the command did not vary,
        m = b and m = k e fit alike, and the commoner scaled faults are preferred.
        """
        ratio = self.sme / self.see if self.see > 1e-12 else 0.0
        b = float(np.clip(self.sm / self.w, thrust_low, thrust_high))
        k_partial = float(np.clip(ratio, 0.0, 0.99))
        k_inverted = float(np.clip(-ratio, 0.0, 1.0))
        rss = {'dead': max(self.smm, 0.0), 'partial': self.rss_scaled(k_partial),
               'inverted': self.rss_scaled(-k_inverted), 'stuck': self.rss_constant(b)}
        # The noise variance: the best fit's, but never below what the thruster showed while
        # healthy (a few samples can make the fit's look much smaller than it is).
        variance = max(min(rss.values()) / max(self.w - 1.0, 1.0), noise_variance,
                       _NOISE_FLOOR ** 2)
        penalty = variance * math.log(max(self.w, math.e))
        scale = reverse_ratio if b < 0.0 else 1.0
        stuck_command = float(np.clip(math.copysign(math.sqrt(abs(b) / scale), b), command_low,
                                      command_high))
        scores = {'dead': (rss['dead'], 0.0),
                  'partial': (rss['partial'] + penalty, k_partial),
                  'inverted': (rss['inverted'] + penalty, k_inverted),
                  'stuck': (rss['stuck'] + 2.0 * penalty, stuck_command)}
        return scores, variance


class _Evidence:
    """
    A thruster's evidence since its test first failed (the onset): two sets of sums.

    All the samples, and those taken once a stuck rotor would have settled (SETTLED_TIME_
    CONSTANTS after the onset). The fits use the settled ones as soon as there are enough:
    a stuck rotor's spin-down is no sample of any fault model, and kept in, it both pulls the
    stuck level toward the speed the rotor had and inflates the fits' noise variance, so that
    no model is decisively better for seconds.
    """

    def __init__(self, settle_s: float) -> None:
        self.settle_s = settle_s
        self.reset(0.0)

    def reset(self, onset: float) -> None:
        self.onset = onset
        self.all = _Sums()
        self.late = _Sums()

    def add(self, expected: float, measured: float, decay: float, time: float) -> None:
        self.all.add(expected, measured, decay)
        if time - self.onset >= self.settle_s:
            self.late.add(expected, measured, decay)
        else:
            self.late.decay(decay)

    @property
    def settled(self) -> bool:
        """Return True once enough samples were taken after the rotor settled."""
        return self.late.w >= SETTLED_MIN_SAMPLES

    @property
    def sums(self) -> _Sums:
        """Return the sums the fits use: the settled samples' once there are enough."""
        return self.late if self.settled else self.all


class FaultDetector:
    """Residual-based fault detection and isolation for every thruster of a vehicle."""

    def __init__(self, vehicle: VehicleConfig, config: DetectorConfig | None = None) -> None:
        """Set up for a vehicle (thruster model and limits); all thrusters start healthy."""
        self._vehicle = vehicle
        self._config = DetectorConfig() if config is None else config
        if not isinstance(self._config, DetectorConfig):
            raise ValueError(f'config must be a DetectorConfig, got {type(config).__name__}')
        n = vehicle.thruster_count
        self._n = n
        self._max_thrust = np.asarray(vehicle.max_thrust, dtype=float)
        reverse = np.asarray(vehicle.reverse_thrust, dtype=float)
        # R / F: the normalised thrust at rotor speed -1 is -R / F. Exactly 1.0 on a symmetric
        # thruster, where every product and quotient with it below is exact: the same bits as
        # before the reverse limit existed.
        self._reverse_ratio = reverse / self._max_thrust
        self._plausible_thrust = PLAUSIBLE_THRUST_FACTOR * np.maximum(self._max_thrust, reverse)
        self._command_min = np.asarray(vehicle.command_min, dtype=float)
        self._command_max = np.asarray(vehicle.command_max, dtype=float)
        self._thrust_low = -self._reverse_ratio * np.abs(np.minimum(self._command_min, 0.0)) ** 2
        self._thrust_high = np.maximum(self._command_max, 0.0) ** 2
        self._tau = float(vehicle.thruster_time_constant)
        self._evidence = [_Evidence(SETTLED_TIME_CONSTANTS * self._tau) for _ in range(n)]
        self._resolve_noise()
        self.reset()

    # ----------------------------------------------------------------------------------- api

    @property
    def config(self) -> DetectorConfig:
        """Return the tuning in use."""
        return self._config

    @config.setter
    def config(self, config: DetectorConfig) -> None:
        """Change the tuning; the filters, evidence and faults found so far are kept."""
        if not isinstance(config, DetectorConfig):
            raise ValueError(f'config must be a DetectorConfig, got {type(config).__name__}')
        self._config = config
        self._resolve_noise()

    @property
    def feedback_noise(self) -> tuple:
        """Return (the thrust-feedback noise std in use, N; 'parameter', 'vehicle', 'default')."""
        return self._noise_std, self._noise_source

    @property
    def thruster_count(self) -> int:
        """Return the number of thrusters watched."""
        return self._n

    @property
    def faults(self) -> FaultState:
        """Return the fault state isolated so far (healthy where nothing is isolated)."""
        return self._faults

    @property
    def time(self) -> float | None:
        """Return the time of the last sample used, None before the first."""
        return self._time

    @property
    def restarts(self) -> int:
        """Return how often a gap or a step back in time restarted the prediction."""
        return self._restarts

    @property
    def duplicates(self) -> int:
        """Return how many samples were dropped for the time of the last one."""
        return self._duplicates

    @property
    def out_of_order(self) -> int:
        """Return how many samples were dropped for arriving after a later one."""
        return self._out_of_order

    def reset(self) -> None:
        """Forget everything: no prediction, all thrusters healthy."""
        n = self._n
        self._time: float | None = None
        self._restarts = 0
        self._duplicates = 0
        self._out_of_order = 0
        self._last_evidence = np.full(n, math.nan)
        self._noise_variance = np.zeros(n)
        self._settle_until = -math.inf
        self._filter_variance = 1.0   # of the filtered noise, per unit of the samples' variance
        self._rotor = np.zeros(n)
        self._expected = np.zeros(n)
        self._measured = np.zeros(n)
        self._rate = np.zeros(n)
        self._state = [STATE_HEALTHY] * n
        self._timer = np.zeros(n)
        self._estimates = [_Estimate('healthy', 1.0) for _ in range(n)]
        self._published = [_Estimate('healthy', 1.0) for _ in range(n)]
        self._scores: list = [None] * n
        self._candidate: list = [None] * n
        for evidence in self._evidence:
            evidence.reset(0.0)
        self._faults = FaultState.healthy(n)

    def update(self, time: float, command: Sequence[float], measured: Sequence[float]) -> bool:
        """
        Process one sample; return True when the isolated faults changed.

        time: s, the stamp of the sample (any clock that increases); command: normalised
        commands applied since the last sample (saturated here again, which changes nothing
        when they already are); measured: thrust per thruster, N. Raises ValueError on a wrong
        length, non-finite input or a thrust beyond PLAUSIBLE_THRUST_FACTOR times the max.
        """
        command = self._vector(command, 'command')
        thrust = self._vector(measured, 'measured')
        if np.any(np.abs(thrust) > self._plausible_thrust):
            raise ValueError(f'measured thrust {thrust.tolist()} N beyond '
                             f'{PLAUSIBLE_THRUST_FACTOR:g} x the max thrust '
                             f'{(self._plausible_thrust / PLAUSIBLE_THRUST_FACTOR).tolist()} N')
        time = float(time)
        if not math.isfinite(time):
            raise ValueError(f'time must be finite, got {time}')
        command = np.clip(command, self._command_min, self._command_max)
        measured_n = thrust / self._max_thrust
        cfg = self._config
        dt = None if self._time is None else time - self._time
        if dt is not None and dt == 0.0:
            self._duplicates += 1
            return False
        if dt is not None and -cfg.max_gap_s <= dt < 0.0:
            self._out_of_order += 1
            return False
        self._time = time
        if dt is None or dt < 0.0 or dt > cfg.max_gap_s:
            # (Re)start from the rotor speeds the measured thrusts imply (the command history
            # is unknown); no evidence from this sample. A new time base (first sample, time
            # source restarted) starts the evidence clock; a gap counts as no evidence.
            self._restarts += dt is not None
            if dt is None or dt < 0.0:
                self._last_evidence = np.full(self._n, time)
            self._rotor = np.clip(
                dynamics.command_for_thrust(measured_n, 1.0, self._reverse_ratio),
                self._command_min, self._command_max)
            self._expected = dynamics.thrust_from_rotor_speed(self._rotor, 1.0,
                                                              self._reverse_ratio)
            self._measured = measured_n.copy()
            self._filter_variance = 1.0     # the filters hold one raw sample
            self._rate = np.zeros(self._n)
            self._settle_until = time + cfg.settle_time_s
            return False
        self._rotor = self._rotor + dynamics.rotor_lag_gain(dt, self._tau) * \
            (command - self._rotor)
        expected_n = dynamics.thrust_from_rotor_speed(self._rotor, 1.0, self._reverse_ratio)
        gain = dynamics.rotor_lag_gain(dt, cfg.filter_time_constant_s)
        self._expected = self._expected + gain * (expected_n - self._expected)
        self._measured = self._measured + gain * (measured_n - self._measured)
        self._filter_variance = (1.0 - gain) ** 2 * self._filter_variance + gain ** 2
        # |de/dt| of the predicted thrust: a timing error of delta gives a residual of about
        # delta |de/dt| (e = T |s| s, ds/dt = (c - s) / tau).
        rate = np.where(self._rotor >= 0.0, 1.0, self._reverse_ratio) * 2.0 * \
            np.abs(self._rotor) * np.abs(command - self._rotor) / self._tau
        self._rate = self._rate + gain * (rate - self._rate)
        if time < self._settle_until:
            return False   # the prediction is still converging from its start
        decay = math.exp(-dt / cfg.estimation_window_s)
        raw_residual = measured_n - expected_n
        # The noise variance of a healthy thruster, from the samples within the detection
        # threshold only: a failure's first samples come while the filtered residual is still
        # rising to the threshold (the thruster still healthy), and they had put the variance,
        # the unit of every BIC margin, at 17 to 85 times the noise's (2e-3 and 1e-2 against
        # 1.2e-4 for 1 N on 90 N), so that no fault model was decisively better for seconds.
        quiet = np.array([state == STATE_HEALTHY and abs(raw_residual[i]) <= self._threshold(i)
                          for i, state in enumerate(self._state)])
        self._noise_variance = np.where(
            quiet, decay * self._noise_variance + (1.0 - decay) * raw_residual ** 2,
            self._noise_variance)
        changed = False
        for i in range(self._n):
            if self._guard_active(i):
                self._last_evidence[i] = time
            changed |= self._step_thruster(i, time, dt, float(expected_n[i]),
                                           float(measured_n[i]), decay)
        if changed:
            self._faults = self._fault_state()
        return changed

    def diagnostics(self) -> tuple:
        """Return a ThrusterDiagnostics per thruster, in thruster order."""
        faults = self._faults
        stuck = faults.stuck_values()
        out = []
        for i in range(self._n):
            estimate = self._estimates[i]
            out.append(ThrusterDiagnostics(
                name=self._vehicle.thrusters[i].name, state=self._state[i], kind=faults.kind(i),
                residual=float(self._measured[i] - self._expected[i]),
                threshold=self._threshold(i), expected=float(self._expected[i]),
                measured=float(self._measured[i]), guard_active=self._guard_active(i),
                evidence_s=float(self._timer[i]), efficiency=float(faults.efficiency[i]),
                stuck_command=float(stuck[i]), inverted=bool(faults.inverted[i]),
                estimated_kind=estimate.kind, estimated_value=float(estimate.value),
                since_evidence_s=self._since_evidence(i)))
        return tuple(out)

    # ------------------------------------------------------------------------------ internals

    def _vector(self, values: Sequence[float], name: str) -> np.ndarray:
        array = np.asarray(values, dtype=float)
        if array.shape != (self._n,):
            raise ValueError(f'{name} must have {self._n} values, got shape {array.shape}')
        if not np.all(np.isfinite(array)):
            raise ValueError(f'{name} must be finite, got {array.tolist()}')
        return array

    def _since_evidence(self, i: int) -> float:
        if self._time is None:
            return math.nan
        return float(self._time - self._last_evidence[i])

    def _resolve_noise(self) -> None:
        """Take the feedback noise from the parameter, else the vehicle file, else the default."""
        std = self._config.thrust_feedback_noise_std
        if std >= 0.0:
            self._noise_std, self._noise_source = std, 'parameter'
        elif self._vehicle.thrust_feedback_noise_std is not None:
            self._noise_std = float(self._vehicle.thrust_feedback_noise_std)
            self._noise_source = 'vehicle'
        else:
            self._noise_std, self._noise_source = DEFAULT_THRUST_FEEDBACK_NOISE_STD, 'default'
        self._noise_fraction = self._noise_std / self._max_thrust    # per sample, normalised

    def _noise_floor(self, i: int) -> float:
        """Return noise_sigmas standard deviations of the thruster's filtered feedback noise."""
        return self._config.noise_sigmas * float(self._noise_fraction[i]) * \
            math.sqrt(self._filter_variance)

    def _threshold(self, i: int) -> float:
        cfg = self._config
        return max(cfg.residual_threshold, self._noise_floor(i)) + \
            cfg.relative_threshold * abs(float(self._expected[i])) + \
            cfg.timing_tolerance_s * float(self._rate[i])

    def _guard_active(self, i: int) -> bool:
        level = max(abs(float(self._expected[i])), abs(float(self._measured[i])))
        return level >= max(self._config.guard, self._noise_floor(i))

    def _step_thruster(self, i: int, time: float, dt: float, expected: float,
                       measured: float, decay: float) -> bool:
        """Advance one thruster's state machine; return True when its published fault changed."""
        if not self._guard_active(i):
            return False   # barely commanded and silent: hold the evidence as it is
        cfg = self._config
        residual = abs(float(self._measured[i] - self._expected[i]))
        threshold = self._threshold(i)
        evidence = self._evidence[i]
        state = self._state[i]
        if state == STATE_HEALTHY:
            if residual <= threshold:
                return False
            self._state[i] = STATE_SUSPECT
            self._timer[i] = 0.0
            evidence.reset(time)
            evidence.add(expected, measured, decay, time)
            self._estimates[i] = self._estimate(i)
            return self._confirm(i)
        if state == STATE_SUSPECT:
            if residual <= threshold:
                self._state[i] = STATE_HEALTHY
                self._timer[i] = 0.0
                self._estimates[i] = _Estimate('healthy', 1.0)
                return False
            self._timer[i] += dt
            evidence.add(expected, measured, decay, time)
            self._estimates[i] = self._estimate(i)
            return self._confirm(i)
        # faulty or clearing
        evidence.add(expected, measured, decay, time)
        self._estimates[i] = self._estimate(i)
        low = residual < cfg.clear_fraction * threshold
        if state == STATE_FAULTY:
            if low:
                self._state[i] = STATE_CLEARING
                self._timer[i] = 0.0
                return False
            return self._republish(i, dt)
        if not low:   # clearing, but the residual is back
            self._state[i] = STATE_FAULTY
            self._timer[i] = 0.0
            return self._republish(i, dt)
        self._timer[i] += dt
        if self._timer[i] >= cfg.clear_time_s and self._healthy_again(i):
            self._state[i] = STATE_HEALTHY
            self._timer[i] = 0.0
            self._estimates[i] = _Estimate('healthy', 1.0)
            self._published[i] = _Estimate('healthy', 1.0)
            return True
        return False

    def _healthy_again(self, i: int) -> bool:
        """
        Return True when the healthy model explains the evidence decisively better.

        Better than the published fault with its published value: a low residual alone is not
        enough, a rotor stuck near the command it is given also has one.
        """
        published = self._published[i]
        evidence = self._evidence[i]
        if published.kind == 'stuck':
            b = abs(published.value) * published.value
            if b < 0.0:
                b = float(self._reverse_ratio[i]) * b
            rss_fault = evidence.sums.rss_constant(b)
        else:
            gain = {'dead': 0.0, 'partial': published.value,
                    'inverted': -published.value}[published.kind]
            rss_fault = evidence.sums.rss_scaled(gain)
        _, variance = self._scores[i]
        return evidence.sums.rss_scaled(1.0) < rss_fault - DECISIVE_BIC * variance

    def _confirm(self, i: int) -> bool:
        """Isolate a suspect thruster once its evidence has lasted long enough."""
        if self._timer[i] < self._config.persistence_s:
            return False
        self._state[i] = STATE_FAULTY
        self._timer[i] = 0.0
        self._published[i] = self._select(i, None)
        self._candidate[i] = None
        return True

    def _select(self, i: int, current: str | None) -> _Estimate:
        """
        Return the fault to publish: a kind changes only on decisive evidence.

        At isolation (current None) the chain is dead, then the better scaled model (partial
        or inverted), then stuck, each taken only when decisively better than the previous.
        A partial or inverted efficiency within update_tolerance of 0 is reported dead.
        """
        scores, variance = self._scores[i]
        margin = DECISIVE_BIC * variance
        # A stuck command is reported once the rotor has settled (_Evidence), not before: a
        # report from the transient was 0.04 to 0.05 off, and a recovery flies on it.
        settled = self._evidence[i].settled
        if current is None:
            kind = 'dead'
            scaled = min(('partial', 'inverted'), key=lambda name: scores[name][0])
            for candidate in (scaled, 'stuck') if settled else (scaled,):
                if scores[candidate][0] < scores[kind][0] - margin:
                    kind = candidate
        else:
            best = self._estimates[i].kind
            if best == 'stuck' and not settled:
                best = current
            kind = best if scores[best][0] < scores[current][0] - margin else current
        value = scores[kind][1]
        if kind in ('partial', 'inverted') and value <= self._config.update_tolerance:
            kind, value = 'dead', 0.0
        return _Estimate(kind, value)

    def _republish(self, i: int, dt: float) -> bool:
        """
        Follow the estimate once a different fault has been selected for persistence_s.

        Different: another kind, or a value more than update_tolerance from the published one;
        between two stuck commands, more than stuck_update_tolerance (config/fault_monitor.yaml
        says why it is finer).
        """
        published = self._published[i]
        selected = self._select(i, published.kind)
        tolerance = self._config.stuck_update_tolerance \
            if selected.kind == published.kind == 'stuck' else self._config.update_tolerance
        if selected.kind == published.kind and \
                abs(selected.value - published.value) <= tolerance:
            self._candidate[i] = None
            return False
        candidate = self._candidate[i]
        if candidate is None or candidate[0].kind != selected.kind or \
                abs(candidate[0].value - selected.value) > tolerance:
            self._candidate[i] = (selected, 0.0)
            return False
        held = candidate[1] + dt
        if held < self._config.persistence_s:
            self._candidate[i] = (candidate[0], held)
            return False
        self._published[i] = selected
        self._candidate[i] = None
        return True

    def _estimate(self, i: int) -> _Estimate:
        """Fit the fault models to the thruster's evidence; return the best by BIC."""
        scores, variance = self._evidence[i].sums.fits(
            float(self._thrust_low[i]), float(self._thrust_high[i]),
            float(self._command_min[i]), float(self._command_max[i]),
            float(self._noise_variance[i]), float(self._reverse_ratio[i]))
        self._scores[i] = (scores, variance)
        kind = min(scores, key=lambda name: scores[name][0])
        return _Estimate(kind, scores[kind][1])

    def _fault_state(self) -> FaultState:
        efficiency, stuck, inverted = [], [], []
        for estimate in self._published:
            eff, stk, inv = 1.0, None, False
            if estimate.kind == 'dead':
                eff = 0.0
            elif estimate.kind == 'partial':
                eff = float(np.clip(estimate.value, 0.0, 1.0))
            elif estimate.kind == 'inverted':
                eff, inv = float(np.clip(estimate.value, 0.0, 1.0)), True
            elif estimate.kind == 'stuck':
                stk = estimate.value
            efficiency.append(eff)
            stuck.append(stk)
            inverted.append(inv)
        return FaultState(tuple(efficiency), tuple(stuck), tuple(inverted))
