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

"""Vehicle description: rigid body, hydrodynamics and thruster layout, loaded from YAML."""

from dataclasses import dataclass, field, replace
from functools import cached_property
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

from auv_fault_recovery.core.model import validation
import numpy as np
import yaml

THRUSTER_GROUPS = ('horizontal', 'vertical')


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def _vector(value: Any, length: int, name: str) -> tuple:
    # A string is iterable too: '123' must not pass as (1, 2, 3); nor true as 1.
    if isinstance(value, (str, bytes, Mapping)) or \
            any(isinstance(v, bool) for v in (value if isinstance(value, Sequence) else ())):
        raise ValueError(f'{name}: expected a list of {length} numbers, got {value!r}')
    try:
        items = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f'{name}: expected a list of {length} numbers, got {value!r}') from None
    if len(items) != length:
        raise ValueError(f'{name}: expected {length} numbers, got {len(items)}')
    if not all(math.isfinite(v) for v in items):
        raise ValueError(f'{name}: numbers must be finite, got {items}')
    return items


def _number(value: Any, name: str, minimum: float | None = None,
            strictly_positive: bool = False) -> float:
    number = validation.number(value, name)
    if not math.isfinite(number):
        raise ValueError(f'{name}: must be finite, got {number}')
    if strictly_positive and number <= 0.0:
        raise ValueError(f'{name}: must be > 0, got {number}')
    if minimum is not None and number < minimum:
        raise ValueError(f'{name}: must be >= {minimum}, got {number}')
    return number


@dataclass(frozen=True)
class ThrusterSpec:
    """One thruster: where it is, which way it pushes, its limits and its force."""

    name: str
    position: tuple        # m, body frame (FRD)
    direction: tuple       # unit vector, body frame: a positive command pushes this way
    command_min: float     # normalised command limits (the driver saturates here)
    command_max: float
    max_thrust: float      # N at a normalised rotor speed of +1 (forward)
    group: str             # 'horizontal' (policy-driven) or 'vertical' (depth hold)
    # N at a rotor speed of -1; None: the same as max_thrust (kept None, so that a replace()
    # of max_thrust keeps the thruster symmetric). A propeller pushes less in reverse (a T200
    # at 16 V: 51.5 N forward, 40.2 N reverse), so the two may differ.
    reverse_thrust: float | None = None

    def __post_init__(self) -> None:
        """Validate the fields; raise ValueError naming the first bad one."""
        prefix = f'thruster {self.name!r}'
        if not self.name:
            raise ValueError('thruster name: must not be empty')
        # Store tuples whatever sequence was given, so the dataclass stays immutable and hashable.
        object.__setattr__(self, 'position', _vector(self.position, 3, f'{prefix}.position'))
        object.__setattr__(self, 'direction', _vector(self.direction, 3, f'{prefix}.direction'))
        direction = np.array(self.direction)
        if abs(np.linalg.norm(direction) - 1.0) > 1e-6:
            raise ValueError(f'{prefix}.direction: must be a unit vector, got {self.direction}')
        if not (-1.0 <= self.command_min < self.command_max <= 1.0) or \
                not (self.command_min <= 0.0 <= self.command_max):
            raise ValueError(
                f'{prefix}.command_limits: need -1 <= min <= 0 <= max <= 1 and min < max, got '
                f'[{self.command_min}, {self.command_max}]')
        _number(self.max_thrust, f'{prefix}.max_thrust', strictly_positive=True)
        if self.reverse_thrust is not None:
            _number(self.reverse_thrust, f'{prefix}.reverse_thrust', strictly_positive=True)
        if self.group not in THRUSTER_GROUPS:
            raise ValueError(f'{prefix}.group: must be one of {THRUSTER_GROUPS}, got '
                             f'{self.group!r}')

    def with_thrust_scaled(self, factor: float) -> 'ThrusterSpec':
        """Return this thruster with both thrust limits times `factor` (a weaker rotor)."""
        return replace(self, max_thrust=self.max_thrust * factor,
                       reverse_thrust=None if self.reverse_thrust is None else
                       self.reverse_thrust * factor)


@dataclass(frozen=True)
class DepthHold:
    """PD gains, in command units, of the depth hold flown by the vertical thrusters."""

    kp: float = 1.0   # 1/m
    kd: float = 2.0   # s/m

    def __post_init__(self) -> None:
        """Validate the gains."""
        _number(self.kp, 'depth_hold.kp', minimum=0.0)
        _number(self.kd, 'depth_hold.kd', minimum=0.0)


@dataclass(frozen=True)
class AttitudeHold:
    """
    PD gains of the roll and pitch hold the vertical thrusters fly beside the depth hold.

    In units of the vertical group's roll (pitch) authority per radian (per rad/s): 1/rad and
    s/rad. All zero (the default): no attitude hold, for a vehicle whose metacentric height keeps
    it level (the Girona 500: 5 cm between its centres of gravity and buoyancy).
    """

    kp_roll: float = 0.0
    kd_roll: float = 0.0
    kp_pitch: float = 0.0
    kd_pitch: float = 0.0

    def __post_init__(self) -> None:
        """Validate the gains."""
        for name in ('kp_roll', 'kd_roll', 'kp_pitch', 'kd_pitch'):
            _number(getattr(self, name), f'attitude_hold.{name}', minimum=0.0)

    @property
    def active(self) -> bool:
        """Return whether any gain is set (the vertical group then levels the vehicle)."""
        return any((self.kp_roll, self.kd_roll, self.kp_pitch, self.kd_pitch))

    @property
    def gains(self) -> tuple:
        """Return (kp_roll, kd_roll, kp_pitch, kd_pitch)."""
        return (self.kp_roll, self.kd_roll, self.kp_pitch, self.kd_pitch)


@dataclass(frozen=True)
class VehicleConfig:
    """Rigid-body and hydrodynamic parameters (Fossen's notation) and the thruster layout."""

    name: str
    mass: float                      # kg
    buoyancy: float                  # N
    center_of_gravity: tuple         # m, body frame
    center_of_buoyancy: tuple        # m, body frame
    inertia: tuple                   # kg m^2, principal moments about the CoG
    added_mass: tuple                # diagonal of M_A
    linear_damping: tuple            # diagonal of the linear part of D
    quadratic_damping: tuple         # diagonal of the quadratic part of D
    thruster_time_constant: float    # s, first-order rotor lag
    thrusters: tuple                 # of ThrusterSpec
    depth_hold: DepthHold = field(default_factory=DepthHold)
    gravity: float = 9.81            # m/s^2
    attitude_hold: AttitudeHold = field(default_factory=AttitudeHold)
    # Standard deviation (N) of the thrust feedback of one thruster (its ESC's estimate or a
    # load cell): what the fault monitor's thresholds scale with and what the mock vehicle
    # adds; None: unknown, the nodes' parameters decide.
    thrust_feedback_noise_std: float | None = None

    def __post_init__(self) -> None:
        """Validate the fields; raise ValueError naming the first bad one."""
        _number(self.mass, 'mass', strictly_positive=True)
        if self.thrust_feedback_noise_std is not None:
            _number(self.thrust_feedback_noise_std, 'thrust_feedback_noise_std', minimum=0.0)
        _number(self.buoyancy, 'buoyancy', minimum=0.0)
        _number(self.gravity, 'gravity', strictly_positive=True)
        for name, length in (('center_of_gravity', 3), ('center_of_buoyancy', 3)):
            object.__setattr__(self, name, _vector(getattr(self, name), length, name))
        for name, length in (('inertia', 3), ('added_mass', 6), ('linear_damping', 6),
                             ('quadratic_damping', 6)):
            values = _vector(getattr(self, name), length, name)
            object.__setattr__(self, name, values)
            if min(values) < 0.0:
                raise ValueError(f'{name}: entries must be >= 0, got {values}')
        if min(self.inertia) <= 0.0:
            raise ValueError(f'inertia: principal moments must be > 0, got {self.inertia}')
        _number(self.thruster_time_constant, 'thruster_time_constant', strictly_positive=True)
        object.__setattr__(self, 'thrusters', tuple(self.thrusters))
        if not all(isinstance(t, ThrusterSpec) for t in self.thrusters):
            raise ValueError('thrusters: expected ThrusterSpec entries')
        if len(self.thrusters) == 0:
            raise ValueError('thrusters: at least one thruster is needed')
        names = [t.name for t in self.thrusters]
        if len(set(names)) != len(names):
            raise ValueError(f'thrusters: names must be unique, got {names}')

    @property
    def thruster_count(self) -> int:
        """Return the number of thrusters."""
        return len(self.thrusters)

    @property
    def thruster_names(self) -> tuple:
        """Return the thruster names in allocation order."""
        return tuple(t.name for t in self.thrusters)

    @property
    def weight(self) -> float:
        """Return W = m g in N."""
        return self.mass * self.gravity

    @cached_property
    def rigid_body_mass_matrix(self) -> np.ndarray:
        """Return M_RB about the body origin (Fossen 2011, eq. 3.44), CoG offset included."""
        from auv_fault_recovery.core.model.dynamics import rigid_body_mass_matrix
        return _read_only(rigid_body_mass_matrix(
            self.mass, np.diag(self.inertia), np.array(self.center_of_gravity)))

    @cached_property
    def added_mass_matrix(self) -> np.ndarray:
        """Return the (diagonal) added-mass matrix M_A."""
        return _read_only(np.diag(np.array(self.added_mass, dtype=float)))

    @cached_property
    def mass_matrix(self) -> np.ndarray:
        """Return M = M_RB + M_A."""
        return _read_only(self.rigid_body_mass_matrix + self.added_mass_matrix)

    @cached_property
    def inverse_mass_matrix(self) -> np.ndarray:
        """Return M^-1, computed once: M is constant."""
        return _read_only(np.linalg.inv(self.mass_matrix))

    @cached_property
    def thruster_allocation(self) -> np.ndarray:
        """
        Return B (6 x n): column j is the wrench of thruster j per newton of thrust.

        Computed from the layout: force f_j = d_j, moment r_j x d_j.
        """
        columns = []
        for thruster in self.thrusters:
            direction = np.array(thruster.direction, dtype=float)
            moment = np.cross(np.array(thruster.position, dtype=float), direction)
            columns.append(np.concatenate([direction, moment]))
        return _read_only(np.array(columns).T)

    @cached_property
    def max_thrust(self) -> np.ndarray:
        """Return each thruster's thrust at full forward rotor speed (+1), N."""
        return _read_only(np.array([t.max_thrust for t in self.thrusters], dtype=float))

    @cached_property
    def reverse_thrust(self) -> np.ndarray:
        """Return each thruster's thrust magnitude at full reverse rotor speed (-1), N."""
        return _read_only(np.array([t.max_thrust if t.reverse_thrust is None else t.reverse_thrust
                                    for t in self.thrusters], dtype=float))

    @cached_property
    def symmetric_thrust(self) -> bool:
        """Return whether every thruster pushes as hard in reverse as forward."""
        return bool(np.array_equal(self.max_thrust, self.reverse_thrust))

    @cached_property
    def command_min(self) -> np.ndarray:
        """Return each thruster's lower command limit."""
        return _read_only(np.array([t.command_min for t in self.thrusters], dtype=float))

    @cached_property
    def command_max(self) -> np.ndarray:
        """Return each thruster's upper command limit."""
        return _read_only(np.array([t.command_max for t in self.thrusters], dtype=float))

    def indices_in_group(self, group: str) -> tuple:
        """Return the indices of the thrusters in a group ('horizontal' or 'vertical')."""
        if group not in THRUSTER_GROUPS:
            raise ValueError(f'group must be one of {THRUSTER_GROUPS}, got {group!r}')
        return tuple(i for i, t in enumerate(self.thrusters) if t.group == group)


def _thruster_from_dict(data: Any, index: int) -> ThrusterSpec:
    where = f'thrusters[{index}]'
    if not isinstance(data, Mapping):
        raise ValueError(f'{where}: expected a mapping, got {data!r}')
    required = {'name', 'position', 'direction', 'command_limits', 'max_thrust', 'group'}
    _reject_unknown(data, required | {'reverse_thrust'}, where)
    for key in sorted(required):
        if key not in data:
            raise ValueError(f'{where}.{key}: missing')
    limits = _vector(data['command_limits'], 2, f'{where}.command_limits')
    try:
        return ThrusterSpec(
            name=str(data['name']),
            position=_vector(data['position'], 3, f'{where}.position'),
            direction=_vector(data['direction'], 3, f'{where}.direction'),
            command_min=limits[0], command_max=limits[1],
            max_thrust=_number(data['max_thrust'], f'{where}.max_thrust',
                               strictly_positive=True),
            group=str(data['group']),
            reverse_thrust=None if data.get('reverse_thrust') is None else _number(
                data['reverse_thrust'], f'{where}.reverse_thrust', strictly_positive=True))
    except ValueError as error:
        raise ValueError(f'{where}: {error}') from None


def _reject_unknown(data: Mapping, known: set, where: str) -> None:
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f'{where}: unknown field(s) {unknown}; known: {sorted(known)}')


def vehicle_config_from_dict(data: Mapping[str, Any]) -> VehicleConfig:
    """Build a validated VehicleConfig from a parsed YAML mapping."""
    if not isinstance(data, Mapping):
        raise ValueError(f'vehicle config: expected a mapping at the top level, got {data!r}')
    required = ('name', 'mass', 'buoyancy', 'center_of_gravity', 'center_of_buoyancy', 'inertia',
                'added_mass', 'linear_damping', 'quadratic_damping', 'thruster_time_constant',
                'thrusters')
    _reject_unknown(data, set(required) | {'depth_hold', 'gravity', 'attitude_hold',
                                           'thrust_feedback_noise_std'}, 'vehicle config')
    for key in required:
        if key not in data:
            raise ValueError(f'{key}: missing')
    thrusters_data = data['thrusters']
    if not isinstance(thrusters_data, Sequence) or isinstance(thrusters_data, str):
        raise ValueError(f'thrusters: expected a list, got {thrusters_data!r}')
    thrusters = tuple(_thruster_from_dict(t, i) for i, t in enumerate(thrusters_data))
    depth = data.get('depth_hold', {}) or {}
    if not isinstance(depth, Mapping):
        raise ValueError(f'depth_hold: expected a mapping, got {depth!r}')
    _reject_unknown(depth, {'kp', 'kd'}, 'depth_hold')
    attitude = data.get('attitude_hold', {}) or {}
    if not isinstance(attitude, Mapping):
        raise ValueError(f'attitude_hold: expected a mapping, got {attitude!r}')
    _reject_unknown(attitude, set(AttitudeHold.__dataclass_fields__), 'attitude_hold')
    return VehicleConfig(
        name=str(data['name']),
        mass=_number(data['mass'], 'mass', strictly_positive=True),
        buoyancy=_number(data['buoyancy'], 'buoyancy', minimum=0.0),
        center_of_gravity=_vector(data['center_of_gravity'], 3, 'center_of_gravity'),
        center_of_buoyancy=_vector(data['center_of_buoyancy'], 3, 'center_of_buoyancy'),
        inertia=_vector(data['inertia'], 3, 'inertia'),
        added_mass=_vector(data['added_mass'], 6, 'added_mass'),
        linear_damping=_vector(data['linear_damping'], 6, 'linear_damping'),
        quadratic_damping=_vector(data['quadratic_damping'], 6, 'quadratic_damping'),
        thruster_time_constant=_number(data['thruster_time_constant'],
                                       'thruster_time_constant', strictly_positive=True),
        thrusters=thrusters,
        depth_hold=DepthHold(kp=_number(depth.get('kp', 1.0), 'depth_hold.kp', minimum=0.0),
                             kd=_number(depth.get('kd', 2.0), 'depth_hold.kd', minimum=0.0)),
        gravity=_number(data.get('gravity', 9.81), 'gravity', strictly_positive=True),
        attitude_hold=AttitudeHold(**{
            name: _number(value, f'attitude_hold.{name}', minimum=0.0)
            for name, value in attitude.items()}),
        thrust_feedback_noise_std=None if data.get('thrust_feedback_noise_std') is None else
        _number(data['thrust_feedback_noise_std'], 'thrust_feedback_noise_std', minimum=0.0))


def load_vehicle_config(path: str | Path) -> VehicleConfig:
    """Load and validate a vehicle YAML file; errors name the file and the field."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as error:
        raise ValueError(f'{path}: cannot read vehicle config: {error}') from None
    except yaml.YAMLError as error:
        raise ValueError(f'{path}: not valid YAML: {error}') from None
    try:
        return vehicle_config_from_dict(data)
    except ValueError as error:
        raise ValueError(f'{path}: {error}') from None


def default_vehicle_config_path() -> Path:
    """Return the path of the bundled Girona 500 config (source tree or installed share)."""
    source = Path(__file__).resolve().parents[3] / 'config' / 'girona500.yaml'
    if source.is_file():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('auv_fault_recovery')) / 'config' / \
            'girona500.yaml'
    except Exception as error:  # noqa: B902 - any lookup failure means "not installed"
        raise ValueError(f'girona500.yaml not found next to the sources nor in the ament '
                         f'index: {error}') from None


def load_default_vehicle() -> VehicleConfig:
    """Load the bundled Girona 500 model."""
    return load_vehicle_config(default_vehicle_config_path())
