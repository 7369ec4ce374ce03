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
What the onboard model may get wrong, per noisy run: model scale factors and a water current.

The robustness runs of the paper perturb only the commands. The vehicle also meets a model that
is wrong (damping, thrust, added mass) and water that moves. A ModelPerturbation holds, for each
of S runs, the factors on the planning model's damping, thrust and added mass and a constant
NED current added to the setup's own (RolloutSetup.current, the planning model's estimate);
rollout.batched_rollout and reference_rollout fly each run in its own water with its own model.
perturbed_vehicle builds the VehicleConfig one row means, so a truth model of a flight and a
perturbation row are the same thing (tests hold the kernel to simulate_step on it).

UncertaintyModel is the distribution the rows are drawn from; sample() is reproducible and
draws from streams of its own, independent of the command noise (rollout.command_noise) under
the same seed. Common random numbers: draw once for M runs and give every candidate the same M
rows (ModelPerturbation.tile, in the layout of planner's np.tile of the noise).
"""

from dataclasses import dataclass, replace
import math

from auv_fault_recovery.core.model.vehicle import VehicleConfig
import numpy as np

# Mixed into the seed so that the model samples and the command noise of one seed differ.
_STREAM_TAG = 0x6d6f64656c      # 'model'


def _read_only(values: np.ndarray) -> np.ndarray:
    values.setflags(write=False)
    return values


@dataclass(frozen=True, eq=False)
class ModelPerturbation:
    """
    Per-run model factors and current of S runs (arrays, read-only).

    damping_scale (S,): factor on the linear and quadratic damping, > 0.
    thrust_scale (S,): factor on every thruster's max thrust, > 0.
    added_mass_scale (S,): factor on the added mass M_A, >= 0.
    current_ned (S, 3): constant water current (north, east, down), m/s, added to the setup's.
    """

    damping_scale: np.ndarray
    thrust_scale: np.ndarray
    added_mass_scale: np.ndarray
    current_ned: np.ndarray

    def __post_init__(self) -> None:
        """Validate shapes and ranges; store read-only float copies."""
        scales = {}
        for name in ('damping_scale', 'thrust_scale', 'added_mass_scale'):
            value = np.array(getattr(self, name), dtype=float)
            if value.ndim != 1 or value.size == 0 or not np.all(np.isfinite(value)):
                raise ValueError(f'{name} must be a non-empty 1-d array of finite numbers, got '
                                 f'shape {value.shape}')
            scales[name] = value
        runs = scales['damping_scale'].size
        for name, value in scales.items():
            if value.shape != (runs,):
                raise ValueError(f'{name} has {value.size} runs, damping_scale {runs}')
            # No added mass is a model (a vehicle in air); no damping or thrust is not one.
            if name == 'added_mass_scale' and np.any(value < 0.0):
                raise ValueError(f'{name} must be >= 0, got {value.min()}')
            if name != 'added_mass_scale' and np.any(value <= 0.0):
                raise ValueError(f'{name} must be > 0, got {value.min()}')
            object.__setattr__(self, name, _read_only(value))
        current = np.array(self.current_ned, dtype=float)
        if current.shape != (runs, 3) or not np.all(np.isfinite(current)):
            raise ValueError(f'current_ned must be ({runs}, 3) finite numbers, got shape '
                             f'{current.shape}')
        object.__setattr__(self, 'current_ned', _read_only(current))

    @classmethod
    def nominal(cls, runs: int) -> 'ModelPerturbation':
        """Return `runs` unperturbed rows: factors 1, no added current."""
        return cls(np.ones(runs), np.ones(runs), np.ones(runs), np.zeros((runs, 3)))

    @property
    def runs(self) -> int:
        """Return S, the number of runs."""
        return self.damping_scale.size

    def row(self, index: int) -> 'ModelPerturbation':
        """Return run `index` alone (S = 1), e.g. for rollout.reference_rollout."""
        if not (-self.runs <= index < self.runs):
            raise ValueError(f'row {index} out of range for {self.runs} runs')
        i = slice(index % self.runs, index % self.runs + 1)
        return ModelPerturbation(self.damping_scale[i], self.thrust_scale[i],
                                 self.added_mass_scale[i], self.current_ned[i])

    def tile(self, repeats: int) -> 'ModelPerturbation':
        """Return the S rows repeated `repeats` times (r0 .. rS-1, r0 ..): one block each."""
        if int(repeats) != repeats or repeats < 1:
            raise ValueError(f'repeats must be an integer >= 1, got {repeats!r}')
        return ModelPerturbation(np.tile(self.damping_scale, repeats),
                                 np.tile(self.thrust_scale, repeats),
                                 np.tile(self.added_mass_scale, repeats),
                                 np.tile(self.current_ned, (repeats, 1)))


def perturbed_vehicle(vehicle: VehicleConfig, damping_scale: float = 1.0,
                      thrust_scale: float = 1.0, added_mass_scale: float = 1.0) -> VehicleConfig:
    """
    Return the vehicle with its damping, every max thrust and its added mass scaled.

    The meaning of one ModelPerturbation row (its current aside, which is the water's):
    batched_rollout with that row flies this vehicle. Factors of 1 return `vehicle` itself.
    """
    for name, value in (('damping_scale', damping_scale), ('thrust_scale', thrust_scale)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f'{name} must be > 0, got {value!r}')
    if not (math.isfinite(added_mass_scale) and added_mass_scale >= 0.0):
        raise ValueError(f'added_mass_scale must be >= 0, got {added_mass_scale!r}')
    if damping_scale == 1.0 and thrust_scale == 1.0 and added_mass_scale == 1.0:
        return vehicle
    return replace(
        vehicle,
        linear_damping=tuple(d * damping_scale for d in vehicle.linear_damping),
        quadratic_damping=tuple(d * damping_scale for d in vehicle.quadratic_damping),
        added_mass=tuple(a * added_mass_scale for a in vehicle.added_mass),
        thrusters=tuple(t.with_thrust_scaled(thrust_scale) for t in vehicle.thrusters))


@dataclass(frozen=True)
class UncertaintyModel:
    """
    The distribution of the per-run model factors and current of the robustness runs.

    Each factor is 1 + N(0, std^2), clipped to [scale_min, scale_max]; the current is
    N(0, current_std^2) on the north and east axes, independently, clipped to +-current_max,
    and 0 down (the vehicle holds depth; a vertical current is the depth hold's to reject).
    The current is centred on RolloutSetup.current, the planning model's estimate.

    Defaults: the issue's mismatch scenario (the mock vehicle at damping_scale = thrust_scale =
    0.8 with a 0.05 m/s current) must be a plausible draw, within about 2 sigma: damping_std
    = thrust_std = 0.1 puts 0.8 at 2 sigma, current_std = 0.03 m/s puts 0.05 m/s on one axis
    at 1.7 sigma. Measured in final positions (surge_port dead, from rest at 5 m depth, the
    planner's default plan to (3, 0) and to (-2, 4) m, 1000 draws of the defaults, no command
    noise; `bench_rollout.py --uncertainty`): the mismatch run ends 3.06 and 3.25 m off, at a
    Mahalanobis distance of 1.81 and 1.80 sigma from the draws' mean, and 23 % and 20 % of
    the draws end farther off: a plausible draw, neither the centre nor the tail (the draws'
    final-position std is 1.7 to 1.8 m per axis; with the plans of the planner before its
    local refinement, ending 0.04 and 0.11 m off: 1.76 and 1.77 sigma). Added mass: UWSim's
    49 kg is an estimate of the same kind as its damping (config/girona500.yaml) and no source
    quotes its error: the same 0.1. The clip keeps every factor positive and a run's model
    recognisably this vehicle's; 3 sigma of the defaults lies well inside.
    """

    damping_std: float = 0.1      # std of the damping factor around 1
    thrust_std: float = 0.1       # std of the thrust factor around 1
    added_mass_std: float = 0.1   # std of the added-mass factor around 1
    current_std: float = 0.03     # m/s, std of the current on each horizontal axis
    scale_min: float = 0.5        # clip of every factor
    scale_max: float = 1.5
    current_max: float = 0.5      # m/s, clip of each horizontal current component

    def __post_init__(self) -> None:
        """Validate: stds >= 0, 0 < scale_min <= 1 <= scale_max, current_max >= 0."""
        for name in ('damping_std', 'thrust_std', 'added_mass_std', 'current_std',
                     'scale_min', 'scale_max', 'current_max'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                    not math.isfinite(value) or value < 0.0:
                raise ValueError(f'uncertainty {name} must be a finite number >= 0, got '
                                 f'{value!r}')
            object.__setattr__(self, name, float(value))
        if not (0.0 < self.scale_min <= 1.0 <= self.scale_max):
            raise ValueError(f'uncertainty scale range must hold 1 with scale_min > 0, got '
                             f'[{self.scale_min}, {self.scale_max}]')

    @property
    def is_nominal(self) -> bool:
        """Return True when every draw is the nominal model (all stds 0)."""
        return (self.damping_std == self.thrust_std == self.added_mass_std ==
                self.current_std == 0.0)

    def sample(self, runs: int, seed: int) -> ModelPerturbation:
        """
        Return `runs` reproducible draws; a stream per quantity, none shared with the noise.

        The same seed gives the same rows; each quantity has its own stream, so setting one
        std to 0 leaves the other quantities' draws unchanged.
        """
        if isinstance(runs, bool) or int(runs) != runs or runs < 1:
            raise ValueError(f'runs must be an integer >= 1, got {runs!r}')
        runs = int(runs)
        streams = [np.random.default_rng(s) for s in
                   np.random.SeedSequence([int(seed), _STREAM_TAG]).spawn(4)]

        def factor(rng: np.random.Generator, std: float) -> np.ndarray:
            return np.clip(1.0 + rng.normal(0.0, 1.0, runs) * std, self.scale_min,
                           self.scale_max)

        current = np.zeros((runs, 3))
        current[:, :2] = np.clip(streams[3].normal(0.0, 1.0, (runs, 2)) * self.current_std,
                                 -self.current_max, self.current_max)
        return ModelPerturbation(damping_scale=factor(streams[0], self.damping_std),
                                 thrust_scale=factor(streams[1], self.thrust_std),
                                 added_mass_scale=factor(streams[2], self.added_mass_std),
                                 current_ned=current)
