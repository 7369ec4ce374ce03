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
The campaign YAML and its expansion into scenarios (one method, one seed each).

A campaign is the product of its grid: fault (type and value) x thruster x start x goal x
condition x variant (recovery-parameter overrides) x seed x method, in that nesting order, so
`--limit N` takes whole groups of methods of the first faults. Keys of the YAML:

  flight: module:function            the flight function (fly_method's signature)
  vehicle: bluerov2_heavy.yaml       the vehicle file the flights fly (default: the bundled
                                     Girona 500): relative to the campaign's folder or to
                                     config/; the thrusters below are its names
  vehicles: [{vehicle: girona500.yaml, thrusters: [surge_port, sway]},
             {vehicle: bluerov2_heavy.yaml, thrusters: [h_front_starboard], faults: [...]}]
                                     several vehicles in one campaign, instead of `vehicle`:
                                     the grid once per entry, whose thrusters, faults and goals
                                     (named by that vehicle's thrusters) replace the top-level
                                     ones; its scenarios follow each other in the entries' order
  methods: all | [none, recovery]    `all` = the flight module's METHODS
  faults: [{type: dead}, {type: partial, value: 0.5}, ...]
                                     a fault may bring others, on named thrusters, `delay_s`
                                     after it (0: the same step), e.g. {type: dead, also:
                                     [{thruster: sway, type: partial, value: 0.5, delay_s: 0}]};
                                     crossed with a thruster it already names, it is skipped
  thrusters: [surge_port, 4]         names or indices of the vehicle's thrusters, or a group
                                     of its file (horizontal, vertical: each of the group's)
  starts: [cruising, rest]
  goals: [[3.0, 0.0], [0.0, 3.0]]    (x, y) m NED; the vehicle starts at (0, 0, 5) heading north
  conditions: {nominal: {}, mismatch: {damping_scale: 0.8, thrust_scale: 0.8,
               current_ned: [0.0, 0.05, 0.0]}}    (also command_noise_std per condition)
  variants: {default: {}, alpha_0.25: {alpha: 0.25}}    recovery-node parameter overrides
  seeds: 3 | [0, 4, 7]               a count (0 .. n - 1) or a list
  scenario: {duration_s: 60.0, ...}  further FlightScenario fields common to every scenario
                                     (numbers, or strings: detection: monitor)

A scenario's id is readable and ends in a hash of everything that defines it (flight, method,
every FlightScenario field, the overrides), so a resumed campaign never mixes in rows flown
under another definition.
"""

import dataclasses
from dataclasses import dataclass
import hashlib
import itertools
import json
import math
from pathlib import Path
from typing import Any, Mapping

import yaml

FAULT_TYPES = ('dead', 'partial', 'stuck', 'inverted')
STARTS = ('rest', 'cruising')
CONFIG_KEYS = {'flight', 'methods', 'faults', 'thrusters', 'starts', 'goals', 'conditions',
               'variants', 'seeds', 'scenario', 'description', 'vehicle', 'vehicles'}
# What an entry of `vehicles` may set beside its vehicle file: what is named by its thrusters
# or depends on its size.
VEHICLE_ENTRY_KEYS = {'vehicle', 'thrusters', 'faults', 'goals'}
CONDITION_KEYS = {'damping_scale', 'thrust_scale', 'current_ned', 'command_noise_std'}
# FlightScenario fields the grid sets; `scenario:` may set any other field for every scenario
# (e.g. duration_s, detection_latency_s or detection, command_noise_std, search_generations).
GRID_SCENARIO_KEYS = {'fault_type', 'fault_thruster', 'fault_value', 'start', 'goal', 'seed',
                      'damping_scale', 'thrust_scale', 'current_ned', 'more_faults'}
ALSO_KEYS = {'thruster', 'type', 'value', 'delay_s'}
DEFAULT_FLIGHT = 'auv_fault_recovery.core.recovery.closed_loop:fly_method'


@dataclass(frozen=True)
class FaultSpec:
    """One fault of the grid: its type and value (efficiency or stuck command)."""

    kind: str
    value: float = 0.0
    # Further faults with it: ((thruster index, thruster name, FaultSpec, delay_s >= 0), ...).
    also: tuple = ()

    def __post_init__(self) -> None:
        """Validate the type and the value's range."""
        if self.kind not in FAULT_TYPES:
            raise ValueError(f'fault type must be one of {FAULT_TYPES}, got {self.kind!r}')
        if not math.isfinite(self.value) or not -1.0 <= self.value <= 1.0:
            raise ValueError(f'fault value must be in [-1, 1], got {self.value!r}')
        if self.kind == 'partial' and not 0.0 <= self.value <= 1.0:
            raise ValueError(f'partial efficiency must be in [0, 1], got {self.value!r}')
        for _, _, other, delay in self.also:
            if other.also or not (math.isfinite(delay) and delay >= 0.0):
                raise ValueError('a further fault is one fault with a delay_s >= 0')

    @property
    def single_label(self) -> str:
        """Return this fault alone, e.g. 'dead', 'partial 0.5'."""
        return self.kind if self.kind in ('dead', 'inverted') else f'{self.kind} {self.value:g}'

    @property
    def label(self) -> str:
        """Return e.g. 'dead', 'partial 0.5', 'dead + sway partial 0.5 @ 20 s'."""
        return ' + '.join([self.single_label] + [
            f'{name} {other.single_label}' + (f' @ {delay:g} s' if delay > 0.0 else '')
            for _, name, other, delay in self.also])

    @property
    def family(self) -> str:
        """
        Return the fault family of the scenario classes: the type, e.g. 'dead'.

        With further faults: 'double dead+partial' (together) or 'later dead+partial' (one
        after the other), 'triple ...', so the heat-map keeps them in rows of their own.
        """
        if not self.also:
            return self.kind
        count = {2: 'double', 3: 'triple'}.get(1 + len(self.also), f'{1 + len(self.also)}x')
        when = 'later' if any(delay > 0.0 for *_, delay in self.also) else count
        return f'{when} {"+".join([self.kind] + [other.kind for _, _, other, _ in self.also])}'

    def more_faults(self) -> tuple:
        """Return the FlightScenario's more_faults: ((thruster, kind, value, delay_s), ...)."""
        return tuple((index, other.kind, other.value, delay)
                     for index, _, other, delay in self.also)


@dataclass(frozen=True)
class Condition:
    """Named water and vehicle conditions: model mismatch, current, command noise."""

    name: str
    damping_scale: float = 1.0
    thrust_scale: float = 1.0
    current_ned: tuple = (0.0, 0.0, 0.0)
    command_noise_std: float | None = None      # None: the campaign's (or the flight's) default

    def __post_init__(self) -> None:
        """Validate the scale factors, the current and the noise."""
        for name in ('damping_scale', 'thrust_scale'):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f'condition {self.name}: {name} must be > 0, got {value!r}')
        current = tuple(float(c) for c in self.current_ned)
        if len(current) != 3 or not all(math.isfinite(c) for c in current):
            raise ValueError(f'condition {self.name}: current_ned must be 3 finite numbers')
        object.__setattr__(self, 'current_ned', current)
        noise = self.command_noise_std
        if noise is not None and (not math.isfinite(noise) or noise < 0.0):
            raise ValueError(f'condition {self.name}: command_noise_std must be >= 0')

    def scenario_fields(self) -> dict:
        """Return the FlightScenario fields this condition sets."""
        fields = {'damping_scale': self.damping_scale, 'thrust_scale': self.thrust_scale,
                  'current_ned': self.current_ned}
        if self.command_noise_std is not None:
            fields['command_noise_std'] = self.command_noise_std
        return fields


@dataclass(frozen=True)
class ScenarioSpec:
    """One task of a campaign: a scenario flown by one method with one seed."""

    scenario_id: str
    method: str
    fault: FaultSpec
    thruster: int
    thruster_name: str
    start: str
    goal: tuple
    condition: Condition
    variant: str
    overrides: tuple          # sorted (name, value) pairs of recovery-node parameters
    seed: int
    scenario: tuple           # sorted (name, value) pairs: the FlightScenario's fields
    vehicle_file: str = ''    # the campaign's vehicle file ('': the flight's default vehicle)
    vehicle_name: str = ''

    @property
    def scenario_class(self) -> str:
        """Return the class of the heat-map and the margin: fault type x start x condition."""
        return f'{self.fault.family} / {self.start} / {self.condition.name}'

    def scenario_kwargs(self) -> dict:
        """Return the FlightScenario keyword arguments."""
        return dict(self.scenario)

    def table_fields(self) -> dict:
        """Return the columns of the results table that describe the scenario."""
        kwargs = self.scenario_kwargs()
        current = kwargs.get('current_ned', (0.0, 0.0, 0.0))
        return {
            'scenario_id': self.scenario_id, 'scenario_class': self.scenario_class,
            'method': self.method, 'seed': self.seed, 'fault_type': self.fault.kind,
            'fault_value': self.fault.value, 'thruster': self.thruster,
            'thruster_name': self.thruster_name, 'start': self.start,
            'goal_x': self.goal[0], 'goal_y': self.goal[1], 'condition': self.condition.name,
            'damping_scale': kwargs.get('damping_scale', 1.0),
            'thrust_scale': kwargs.get('thrust_scale', 1.0),
            'current_north': current[0], 'current_east': current[1],
            'command_noise_std': kwargs.get('command_noise_std', ''),
            'variant': self.variant, 'overrides': json.dumps(dict(self.overrides),
                                                             sort_keys=True),
            'faults': f'{self.thruster_name} {self.fault.label}',
            'vehicle': self.vehicle_name,
        }

    def to_task(self) -> dict:
        """Return what a Dask worker needs, as plain data (no classes of this package)."""
        task = {'scenario_id': self.scenario_id, 'method': self.method,
                'scenario': self.scenario_kwargs(), 'overrides': dict(self.overrides)}
        if self.vehicle_file:
            task['vehicle'] = self.vehicle_file
        return task


@dataclass(frozen=True)
class CampaignConfig:
    """A validated campaign: the flight, the grid's axes, the methods (None = all)."""

    flight: str
    faults: tuple
    thrusters: tuple
    starts: tuple
    goals: tuple
    conditions: tuple
    variants: tuple           # (name, sorted (parameter, value) pairs)
    seeds: tuple
    methods: tuple | None = None
    common: tuple = ()        # sorted (name, value) pairs: FlightScenario fields for all
    description: str = ''
    vehicle_file: str = ''    # the `vehicle` key, resolved ('': the flight's default vehicle)
    vehicle_name: str = ''
    vehicle_thrusters: tuple = ()   # its thruster names, which the grid's thrusters name
    # A campaign of several vehicles (`vehicles`): one campaign per vehicle, expanded in turn;
    # the fields above are then the first one's.
    parts: tuple = ()

    @property
    def vehicle_names(self) -> tuple:
        """Return the names of the vehicles it flies ('' for the flight's default)."""
        return tuple(p.vehicle_name for p in self.parts) if self.parts else (self.vehicle_name,)

    def __post_init__(self) -> None:
        """Check that no axis is empty and that names are unique."""
        if ':' not in self.flight:
            raise ValueError(f'flight must be module:function, got {self.flight!r}')
        for name in ('faults', 'thrusters', 'starts', 'goals', 'conditions', 'variants',
                     'seeds'):
            if not getattr(self, name):
                raise ValueError(f'campaign: {name} must not be empty')
        for name, labels in (('conditions', [c.name for c in self.conditions]),
                             ('variants', [v[0] for v in self.variants])):
            if len(set(labels)) != len(labels):
                raise ValueError(f'campaign: {name} names must be unique, got {labels}')
        if self.methods is not None and len(set(self.methods)) != len(self.methods):
            raise ValueError(f'campaign: methods must be unique, got {self.methods}')

    def with_flight(self, flight: str) -> 'CampaignConfig':
        """Return the campaign with another flight function."""
        return dataclasses.replace(self, flight=flight)


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{where} must be a number, got {value!r}')
    return float(value)


def _list(data: Mapping, key: str, default=None) -> list:
    value = data.get(key, default)
    if not isinstance(value, list):
        raise ValueError(f'campaign: {key} must be a list, got {value!r}')
    return value


def _thruster_index(value: Any, names: tuple) -> int:
    if isinstance(value, str) and value in names:
        return names.index(value)
    if isinstance(value, int) and not isinstance(value, bool) and 0 <= value < len(names):
        return value
    raise ValueError(f'campaign: thruster must be an index below {len(names)} or one of '
                     f'{names}, got {value!r}')


def _grid_thrusters(values: list, names: tuple, model) -> tuple:
    """Return the grid's thruster indices: names, indices, or a group of the vehicle file."""
    from auv_fault_recovery.core.model import load_default_vehicle, THRUSTER_GROUPS
    indices = []
    for value in values:
        if isinstance(value, str) and value in THRUSTER_GROUPS and value not in names:
            model = model or load_default_vehicle()
            indices.extend(model.indices_in_group(value))
        else:
            indices.append(_thruster_index(value, names))
    if len(set(indices)) != len(indices):
        raise ValueError(f'campaign: thrusters name a thruster twice: {values}')
    return tuple(indices)


def _overrides(data: Any, where: str) -> tuple:
    if data is None:
        return ()
    if not isinstance(data, Mapping):
        raise ValueError(f'{where} must be a mapping of parameter: value, got {data!r}')
    for name, value in data.items():
        if not isinstance(name, str) or not isinstance(value, (bool, int, float, str)):
            raise ValueError(f'{where}: {name!r}: value must be a scalar, got {value!r}')
    return tuple(sorted(data.items()))


def _vehicle_file(value: Any, folder: Path | None) -> Path:
    """Return the `vehicle` key's file: as given, in the campaign's folder, or in config/."""
    if not isinstance(value, str) or not value:
        raise ValueError(f'campaign: vehicle must be a vehicle file name, got {value!r}')
    for candidate in (Path(value), *((folder / value,) if folder else ()),
                      Path(__file__).resolve().parents[2] / 'config' / value):
        if candidate.is_file():
            return candidate.resolve()
    return bundled_config_path(Path(value).name)


def campaign_config_from_dict(data: Any, thruster_names: tuple,
                              folder: Path | None = None) -> CampaignConfig:
    """
    Return the validated campaign of a parsed YAML mapping (thrusters by these names).

    With a `vehicle` key the thrusters are that vehicle's (thruster_names is not used); folder:
    where a relative vehicle file is looked for first (the campaign file's).
    """
    if not isinstance(data, Mapping):
        raise ValueError('campaign: the file must hold a mapping')
    unknown = set(data) - CONFIG_KEYS
    if unknown:
        raise ValueError(f'campaign: unknown keys {sorted(unknown)} (known: '
                         f'{sorted(CONFIG_KEYS)})')
    if 'vehicles' in data:
        return _several_vehicles(data, thruster_names, folder)
    vehicle, model = {}, None
    if 'vehicle' in data:
        from auv_fault_recovery.core.model import load_vehicle_config
        path = _vehicle_file(data['vehicle'], folder)
        model = load_vehicle_config(path)
        thruster_names = model.thruster_names
        vehicle = {'vehicle_file': str(path), 'vehicle_name': model.name,
                   'vehicle_thrusters': tuple(model.thruster_names)}
    faults = []
    for item in _list(data, 'faults'):
        if not isinstance(item, Mapping) or set(item) - {'type', 'value', 'also'}:
            raise ValueError(f'campaign: a fault is {{type: T, value: V[, also: [...]]}}, got '
                             f'{item!r}')
        also = []
        for other in item.get('also', []) or []:
            if not isinstance(other, Mapping) or set(other) - ALSO_KEYS or \
                    'thruster' not in other:
                raise ValueError(f'campaign: a further fault is {{thruster: T, type: K, value: '
                                 f'V, delay_s: S}}, got {other!r}')
            index = _thruster_index(other['thruster'], thruster_names)
            also.append((index, thruster_names[index],
                         FaultSpec(str(other.get('type')),
                                   _number(other.get('value', 0.0), 'fault value')),
                         _number(other.get('delay_s', 0.0), 'delay_s')))
        faults.append(FaultSpec(str(item.get('type')),
                                _number(item.get('value', 0.0), 'fault value'), tuple(also)))
    thrusters = _grid_thrusters(_list(data, 'thrusters'), thruster_names, model)
    starts = tuple(_list(data, 'starts', ['rest']))
    for start in starts:
        if start not in STARTS:
            raise ValueError(f'campaign: start must be one of {STARTS}, got {start!r}')
    goals = []
    for goal in _list(data, 'goals'):
        if not isinstance(goal, list) or len(goal) != 2:
            raise ValueError(f'campaign: a goal is [x, y], got {goal!r}')
        goals.append(tuple(_number(g, 'goal coordinate') for g in goal))
    raw_conditions = data.get('conditions', {'nominal': {}})
    if not isinstance(raw_conditions, Mapping):
        raise ValueError('campaign: conditions must map names to settings')
    conditions = []
    for name, settings in raw_conditions.items():
        settings = settings or {}
        if not isinstance(settings, Mapping) or set(settings) - CONDITION_KEYS:
            raise ValueError(f'campaign: condition {name}: settings must be among '
                             f'{sorted(CONDITION_KEYS)}, got {settings!r}')
        conditions.append(Condition(str(name), **{
            key: (tuple(value) if isinstance(value, list) else _number(value, key))
            for key, value in settings.items()}))
    raw_variants = data.get('variants', {'default': {}})
    if not isinstance(raw_variants, Mapping):
        raise ValueError('campaign: variants must map names to parameter overrides')
    variants = tuple((str(name), _overrides(overrides, f'campaign: variant {name}'))
                     for name, overrides in raw_variants.items())
    seeds = data.get('seeds', 1)
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        if seeds < 1:
            raise ValueError('campaign: seeds must be a count >= 1 or a list')
        seeds = list(range(seeds))
    if not isinstance(seeds, list) or not all(
            isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2 ** 31 for s in seeds):
        raise ValueError(f'campaign: seeds must be a count or a list of seeds, got {seeds!r}')
    methods = data.get('methods', 'all')
    if methods == 'all':
        methods = None
    elif not isinstance(methods, list) or not all(isinstance(m, str) for m in methods):
        raise ValueError(f"campaign: methods must be 'all' or a list of names, got {methods!r}")
    common = data.get('scenario', {}) or {}
    if not isinstance(common, Mapping) or set(common) & GRID_SCENARIO_KEYS:
        raise ValueError(f'campaign: scenario sets FlightScenario fields other than the '
                         f"grid's {sorted(GRID_SCENARIO_KEYS)}, got {common!r}")
    for key, value in common.items():
        if not isinstance(value, str):      # a string field (detection) is the flight's to check
            _number(value, f'campaign: scenario: {key}')
    return CampaignConfig(
        flight=str(data.get('flight', DEFAULT_FLIGHT)), faults=tuple(faults),
        thrusters=thrusters, starts=starts, goals=tuple(goals), conditions=tuple(conditions),
        variants=variants, seeds=tuple(seeds),
        methods=None if methods is None else tuple(methods),
        common=tuple(sorted(common.items())),
        description=str(data.get('description', '')), **vehicle)


def _several_vehicles(data: Mapping, thruster_names: tuple,
                      folder: Path | None) -> CampaignConfig:
    """Return the campaign of a `vehicles` list: one part per entry (module docstring)."""
    entries = data['vehicles']
    if 'vehicle' in data:
        raise ValueError('campaign: give either vehicle or vehicles, not both')
    if not isinstance(entries, list) or not entries:
        raise ValueError(f'campaign: vehicles must be a non-empty list, got {entries!r}')
    base = {key: value for key, value in data.items() if key != 'vehicles'}
    parts = []
    for number, entry in enumerate(entries):
        where = f'campaign: vehicles[{number}]'
        if not isinstance(entry, Mapping) or 'vehicle' not in entry or \
                set(entry) - VEHICLE_ENTRY_KEYS:
            raise ValueError(f'{where}: an entry is {{vehicle: FILE[, thrusters, faults, '
                             f'goals]}}, got {entry!r}')
        try:
            parts.append(campaign_config_from_dict({**base, **entry}, thruster_names, folder))
        except ValueError as error:
            raise ValueError(f'{where}: {error}') from None
    names = [p.vehicle_name for p in parts]
    if len(set(names)) != len(names):
        raise ValueError(f'campaign: vehicles must be different vehicles, got {names}')
    return dataclasses.replace(parts[0], parts=tuple(parts))


def load_campaign_config(path: str | Path, thruster_names: tuple) -> CampaignConfig:
    """Load and validate a campaign YAML; errors name the file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as error:
        raise ValueError(f'{path}: cannot read the campaign: {error}') from None
    except yaml.YAMLError as error:
        raise ValueError(f'{path}: not valid YAML: {error}') from None
    try:
        return campaign_config_from_dict(data, thruster_names, path.parent)
    except (TypeError, ValueError) as error:
        raise ValueError(f'{path}: {error}') from None


def bundled_config_path(name: str = 'campaign_default.yaml') -> Path:
    """Return a campaign bundled in config/ (source tree or installed share)."""
    source = Path(__file__).resolve().parents[2] / 'config' / name
    if source.is_file():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('auv_fault_recovery')) / 'config' / name
    except Exception as error:  # noqa: B902 - any lookup failure means "not installed"
        raise ValueError(f'{name} not found next to the sources nor in the ament index: '
                         f'{error}') from None


def _digest(flight: str, method: str, scenario: tuple, overrides: tuple) -> str:
    text = json.dumps([flight, method, scenario, overrides], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def expand(config: CampaignConfig, methods: tuple, thruster_names: tuple) -> list:
    """Return the campaign's scenarios in grid order (see the module docstring)."""
    if not methods:
        raise ValueError('campaign: no method to fly')
    if config.parts:
        return [spec for part in config.parts for spec in expand(part, methods, thruster_names)]
    thruster_names = config.vehicle_thrusters or thruster_names
    prefix = f'{config.vehicle_name}-' if config.vehicle_file else ''
    specs = []
    for fault, thruster, start, goal, condition, (variant, overrides), seed, method in \
            itertools.product(config.faults, config.thrusters, config.starts, config.goals,
                              config.conditions, config.variants, config.seeds, methods):
        if thruster in [index for index, *_ in fault.also]:
            continue        # a further fault on the thruster that fails first
        fields = dict(config.common)
        fields.update(condition.scenario_fields())
        fields.update(fault_type=fault.kind, fault_thruster=thruster,
                      fault_value=fault.value, start=start, goal=goal, seed=seed)
        if fault.also:
            fields['more_faults'] = fault.more_faults()
        scenario = tuple(sorted(fields.items()))
        extra = ''.join(f'+{name}.{other.kind}' + (f'@{delay:g}' if delay > 0.0 else '')
                        for _, name, other, delay in fault.also)
        readable = (f'{prefix}{fault.kind}'
                    f'{"" if fault.kind in ("dead", "inverted") else fault.value}'
                    f'-{thruster_names[thruster]}{extra}-{start}-{goal[0]:g},{goal[1]:g}'
                    f'-{condition.name}-{variant}-s{seed}-{method}')
        # The vehicle enters the digest only when the campaign names one: the ids of the
        # bundled vehicle's campaigns stay what they were.
        defined = scenario + ((('vehicle', config.vehicle_name),) if prefix else ())
        specs.append(ScenarioSpec(
            scenario_id=f'{readable}-{_digest(config.flight, method, defined, overrides)}',
            method=method, fault=fault, thruster=thruster,
            thruster_name=thruster_names[thruster], start=start, goal=goal,
            condition=condition, variant=variant, overrides=overrides, seed=seed,
            scenario=scenario, vehicle_file=config.vehicle_file,
            vehicle_name=config.vehicle_name))
    return specs
