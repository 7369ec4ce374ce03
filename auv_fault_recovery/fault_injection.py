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
The faults the mock vehicle injects: any number, each on its thruster from its sim time (#30).

ROS-free, shared by mock_vehicle_node (its fault parameters) and the demo (--add-fault), so that
both take a thruster by name or index, know the same kinds and refuse the same values.

The mock vehicle's fault list (fault_list), from its parameters:
  - the single-fault shorthand, fault_thruster / fault_type / fault_value / fault_start_time, is
    one fault when fault_type is not 'none' (as before the arrays);
  - the parallel arrays fault_thrusters (names or indices, as strings), fault_types,
    fault_values and fault_start_times add one fault per entry of fault_types. fault_thrusters
    has one entry per fault; fault_values and fault_start_times one per fault or none (then
    every value is 0, and every fault starts at fault_start_time). An empty fault_types
    disarms the arrays whatever the others hold: set it last (or all at once, atomically), as
    the shorthand's fault_type.
A thruster may fail once in the list (shorthand and arrays together): a second entry for it is
refused. partial takes an efficiency in [0, 1], stuck a command within the thruster's limits;
dead and inverted take no value. A fault is active from its start time on: fault_events gives
the fault set of the vehicle from each start time on.
"""

from dataclasses import dataclass
import math
from typing import Sequence

from auv_fault_recovery.core.model import FaultState

FAULT_TYPES = ('none', 'dead', 'partial', 'stuck', 'inverted')     # the shorthand's fault_type
KINDS = FAULT_TYPES[1:]
VALUED = ('partial', 'stuck')       # the kinds that take a value
SHORTHAND = ('fault_thruster', 'fault_type', 'fault_value', 'fault_start_time')
ARRAYS = ('fault_thrusters', 'fault_types', 'fault_values', 'fault_start_times')
PARAMETERS = SHORTHAND + ARRAYS
START_LIMIT_S = 1e9                 # the range of fault_start_time


@dataclass(frozen=True)
class InjectedFault:
    """One fault: thruster index, kind, value (partial: efficiency, stuck: command), start s."""

    thruster: int
    kind: str
    value: float = 0.0
    start_s: float = 0.0

    def argument(self) -> float | None:
        """Return the value FaultState.with_fault takes: the value of partial and stuck only."""
        return self.value if self.kind in VALUED else None

    def spec(self, names: Sequence[str]) -> str:
        """Return the fault as the demo's --add-fault writes it, e.g. 'sway:partial:0.5@9'."""
        value = f':{self.value:g}' if self.kind in VALUED else ''
        return f'{names[self.thruster]}:{self.kind}{value}@{self.start_s:g}'

    def as_dict(self, names: Sequence[str]) -> dict:
        """Return the fault as JSON-friendly values."""
        return {'thruster': self.thruster, 'name': names[self.thruster], 'kind': self.kind,
                'value': self.value, 'start_s': self.start_s}


def thruster_index(text, names: Sequence[str]) -> int:
    """Return the index of a thruster given by name or index (int or str); ValueError if none."""
    text = str(text).strip()
    if text in names:
        return list(names).index(text)
    try:
        index = int(text)
    except ValueError:
        raise ValueError(f'unknown thruster {text!r}: a name of {tuple(names)} or an index '
                         f'0..{len(names) - 1}') from None
    if not 0 <= index < len(names):
        raise ValueError(f'thruster index {index} is out of range 0..{len(names) - 1} '
                         f'{tuple(names)}')
    return index


def check_fault(fault: InjectedFault, names: Sequence[str], command_limits: tuple | None = None,
                value_name: str = 'the value') -> None:
    """
    Raise ValueError (with the reason) unless the fault can be injected.

    command_limits: (minimums, maximums) of the thrusters' commands, for a stuck command; None
    checks [-1, 1]. value_name: what the reason calls the value (a parameter, an option).
    """
    if fault.kind not in KINDS:
        raise ValueError(f'the fault kind must be one of {KINDS}, got {fault.kind!r}')
    if not 0 <= fault.thruster < len(names):
        raise ValueError(f'thruster index {fault.thruster} is out of range 0..{len(names) - 1}')
    if not math.isfinite(fault.value):
        raise ValueError(f'{value_name} must be finite, got {fault.value}')
    if not (math.isfinite(fault.start_s) and 0.0 <= fault.start_s <= START_LIMIT_S):
        raise ValueError(f'a fault starts at a sim time in [0, {START_LIMIT_S:g}] s, got '
                         f'{fault.start_s}')
    if fault.kind == 'partial' and not 0.0 <= fault.value <= 1.0:
        raise ValueError(f'a partial fault needs {value_name} (efficiency) in [0, 1], got '
                         f'{fault.value}')
    low, high = (-1.0, 1.0) if command_limits is None else \
        (float(command_limits[0][fault.thruster]), float(command_limits[1][fault.thruster]))
    if fault.kind == 'stuck' and not low <= fault.value <= high:
        raise ValueError(f'a stuck fault needs {value_name} (command) within '
                         f'{names[fault.thruster]} limits [{low:g}, {high:g}], got {fault.value}')


def check_distinct(faults: Sequence[InjectedFault], names: Sequence[str]) -> None:
    """Raise ValueError if a thruster fails twice in the list."""
    seen: set = set()
    for fault in faults:
        if fault.thruster in seen:
            raise ValueError(f'{names[fault.thruster]} fails twice in the fault list: one fault '
                             'per thruster')
        seen.add(fault.thruster)


def fault_list(values: dict, names: Sequence[str],
               command_limits: tuple | None = None) -> list:
    """
    Return the InjectedFaults the mock vehicle's fault parameters ask for (module docstring).

    values: parameter name -> value (a missing or None value counts as its default). Raises
    ValueError with the reason for a setting that cannot be injected.
    """
    def get(name: str, default):
        value = values.get(name)
        return default if value is None else value

    faults = []
    kind = get('fault_type', 'none')
    if kind not in FAULT_TYPES:
        raise ValueError(f'fault_type must be one of {FAULT_TYPES}, got {kind!r}')
    default_start = float(get('fault_start_time', 0.0))
    if kind != 'none':
        index = int(get('fault_thruster', -1))
        if not 0 <= index < len(names):
            raise ValueError(f'fault_type {kind!r} needs fault_thruster in 0..{len(names) - 1} '
                             f'{tuple(names)}, got {index}; set fault_thruster first')
        fault = InjectedFault(index, kind, float(get('fault_value', 0.0)), default_start)
        check_fault(fault, names, command_limits, 'fault_value')
        faults.append(fault)
    kinds = [str(k) for k in get('fault_types', ())]
    if kinds:
        faults += _array_faults(kinds, [str(t) for t in get('fault_thrusters', ())],
                                [float(v) for v in get('fault_values', ())],
                                [float(s) for s in get('fault_start_times', ())],
                                default_start, names, command_limits)
    check_distinct(faults, names)
    return faults


def _array_faults(kinds: list, thrusters: list, numbers: list, starts: list,
                  default_start: float, names: Sequence[str], command_limits) -> list:
    count = len(kinds)
    if len(thrusters) != count:
        raise ValueError(f'fault_thrusters has {len(thrusters)} entries for the {count} of '
                         'fault_types: the arrays are parallel (set fault_types last, or all '
                         'at once)')
    for name, array in (('fault_values', numbers), ('fault_start_times', starts)):
        if array and len(array) != count:
            raise ValueError(f'{name} has {len(array)} entries for the {count} of fault_types '
                             '(one per fault, or none)')
    faults = []
    for i, kind in enumerate(kinds):
        if kind not in KINDS:
            raise ValueError(f'fault_types[{i}] must be one of {KINDS}, got {kind!r}')
        if kind in VALUED and not numbers:
            raise ValueError(f'fault_types[{i}] {kind!r} needs its value in fault_values')
        try:
            index = thruster_index(thrusters[i], names)
        except ValueError as error:
            raise ValueError(f'fault_thrusters[{i}]: {error}') from None
        fault = InjectedFault(index, kind, numbers[i] if numbers else 0.0,
                              starts[i] if starts else default_start)
        check_fault(fault, names, command_limits, f'fault_values[{i}]')
        faults.append(fault)
    return faults


def fault_events(faults: Sequence[InjectedFault], thruster_count: int) -> list:
    """Return [(start s, the fault set from then on)] in time order, one entry per start."""
    events: list = []
    state = FaultState.healthy(thruster_count)
    for fault in sorted(faults, key=lambda f: f.start_s):
        state = state.with_fault(fault.thruster, kind=fault.kind, value=fault.argument())
        if events and events[-1][0] == fault.start_s:
            events[-1] = (fault.start_s, state)
        else:
            events.append((fault.start_s, state))
    return events


def describe(faults: Sequence[InjectedFault], names: Sequence[str]) -> str:
    """Return the list in words, e.g. 'surge_port dead from 4.5 s, sway partial 0.5 from 9 s'."""
    if not faults:
        return 'no fault'
    return ', '.join(f'{names[f.thruster]} {f.kind}' +
                     (f' {f.value:g}' if f.kind in VALUED else '') + f' from {f.start_s:g} s'
                     for f in faults)


def parse_spec(text: str, names: Sequence[str], default_start_s: float,
               command_limits: tuple | None = None) -> InjectedFault:
    """
    Return the fault of a THRUSTER:KIND[:VALUE][@SECONDS] spec (the demo's --add-fault).

    THRUSTER: a name or an index; VALUE: partial's efficiency or stuck's command (the other
    kinds take none); SECONDS (>= 0): the start, default default_start_s. ValueError says why.
    """
    body, at, seconds = str(text).partition('@')
    parts = [part.strip() for part in body.split(':')]
    if len(parts) not in (2, 3) or not all(parts) or (at and not seconds.strip()):
        raise ValueError(f'{text!r} is not THRUSTER:KIND[:VALUE][@SECONDS], e.g. '
                         f'{names[0]}:dead or {names[-1]}:partial:0.5@9')
    index = thruster_index(parts[0], names)
    kind = parts[1]
    if kind not in KINDS:
        raise ValueError(f'{text!r}: unknown fault kind {kind!r}, one of {KINDS}')
    value = 0.0
    if len(parts) == 3:
        if kind not in VALUED:
            raise ValueError(f'{text!r}: a {kind} fault takes no VALUE')
        try:
            value = float(parts[2])
        except ValueError:
            raise ValueError(f'{text!r}: VALUE {parts[2]!r} is not a number') from None
    elif kind in VALUED:
        what = 'an efficiency in [0, 1]' if kind == 'partial' else 'the command it is stuck at'
        raise ValueError(f'{text!r}: a {kind} fault needs a VALUE, {what}')
    start = default_start_s
    if at:
        try:
            start = float(seconds)
        except ValueError:
            raise ValueError(f'{text!r}: SECONDS {seconds!r} is not a number') from None
        if not (math.isfinite(start) and start >= 0.0):
            raise ValueError(f'{text!r}: SECONDS must be >= 0 (after the goal is sent), got '
                             f'{seconds}')
    fault = InjectedFault(index, kind, value, start)
    try:
        check_fault(fault, names, command_limits, 'VALUE')
    except ValueError as error:
        raise ValueError(f'{text!r}: {error}') from None
    return fault
