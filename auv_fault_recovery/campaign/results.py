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
The results table of a campaign: one CSV row per scenario, appended as each one completes.

CSV rather than Parquet: rows are appended one at a time as they arrive (a crash loses at most
the row being written), and it needs no pyarrow. Every row is flushed and fsynced. A torn last
line (a crash mid-write) is cut off when the table is opened again; when a scenario id appears
more than once (rerun with --retry-errors), the last row counts.

Columns: the scenario's (grid.ScenarioSpec.table_fields), the flight result's standard fields
(RESULT_COLUMNS: `error` is what the flight itself reports, e.g. a failed recovery; `reached`
the arrival at T and `held` the stricter criterion, with the `holds_position`,
`hold_max_error_m` and `end_speed_mps` it judges by, core/recovery/closed_loop.py; `cpu_s` the
whole flight's CPU of the method and `budget` what bounds it; a field the flight does not
report is an empty cell), `exception` (what the flight raised: such a scenario has no result
and is left out of the shares), `extra` (JSON of any further fields the flight returns) and
the bookkeeping of the run (`task_s`, `worker`), which with `compute_s` and `cpu_s` differ
between runs and are left out of comparisons (comparable_rows).
"""

import csv
import json
import math
import os
from pathlib import Path
from typing import Iterable

SCENARIO_COLUMNS = (
    'scenario_id', 'scenario_class', 'method', 'seed', 'fault_type', 'fault_value', 'thruster',
    'thruster_name', 'start', 'goal_x', 'goal_y', 'condition', 'damping_scale', 'thrust_scale',
    'current_north', 'current_east', 'command_noise_std', 'variant', 'overrides', 'faults',
    'vehicle')
RESULT_COLUMNS = ('final_error_m', 'time_to_near_s', 'reached', 'feasible', 'replans',
                  'strategy', 'compute_s', 'error', 'held', 'holds_position',
                  'hold_max_error_m', 'end_speed_mps', 'cpu_s', 'budget', 'max_tilt_deg',
                  'max_depth_error_m')
RUN_COLUMNS = ('exception', 'extra', 'task_s', 'worker')
COLUMNS = SCENARIO_COLUMNS + RESULT_COLUMNS + RUN_COLUMNS
# What differs between two runs of the same scenario: timings and placement.
NONDETERMINISTIC_COLUMNS = ('compute_s', 'cpu_s', 'task_s', 'worker')
TABLE_NAME = 'results.csv'


def _cell(value) -> str:
    """Return a value as written to the CSV (floats at full precision, bools as true/false)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ('nan' if math.isnan(value) else
                                                         ('inf' if value > 0 else '-inf'))
    return '' if value is None else str(value)


def make_row(fields: dict, result: dict, task_s: float, worker: str,
             exception: str = '') -> dict:
    """Return a table row (all strings): scenario fields, flight result, what raised."""
    row = {name: _cell(fields.get(name)) for name in SCENARIO_COLUMNS}
    for name in RESULT_COLUMNS:
        row[name] = _cell(result.get(name))
    extra = {k: v for k, v in result.items()
             if k not in RESULT_COLUMNS and k not in SCENARIO_COLUMNS}
    row['extra'] = json.dumps(extra, sort_keys=True, default=str) if extra else ''
    row['exception'] = exception
    row['task_s'] = _cell(float(task_s))
    row['worker'] = worker
    return row


class ResultsTable:
    """An append-only CSV of campaign rows, opened for resuming."""

    def __init__(self, path: str | Path) -> None:
        """Open (or create) the table at `path`, repairing a torn last line."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists() and self.path.stat().st_size > 0:
            data = self.path.read_bytes()
            if not data.endswith(b'\n'):
                # A crash mid-row: drop the partial row, it is flown again.
                self.path.write_bytes(data[:data.rfind(b'\n') + 1])
            with self.path.open(newline='') as stream:
                header = next(csv.reader(stream), None)
            if header is not None and tuple(header) != COLUMNS:
                raise ValueError(f'{self.path}: not a campaign table of this version (columns '
                                 f'{header[:4]}...); use another output folder')
        if not self.path.exists() or self.path.stat().st_size == 0:
            with self.path.open('w', newline='') as stream:
                csv.writer(stream).writerow(COLUMNS)
        self._stream = self.path.open('a', newline='')
        self._writer = csv.DictWriter(self._stream, fieldnames=COLUMNS)

    def append(self, row: dict) -> None:
        """Write one row and make it durable before returning."""
        self._writer.writerow(row)
        self._stream.flush()
        os.fsync(self._stream.fileno())

    def close(self) -> None:
        """Close the file."""
        self._stream.close()

    def __enter__(self) -> 'ResultsTable':
        """Return the open table."""
        return self

    def __exit__(self, *exc) -> None:
        """Close the table."""
        self.close()


def read_rows(path: str | Path) -> list:
    """Return the rows of a table (last row per scenario id), in file order; [] if none."""
    path = Path(path)
    if not path.exists():
        return []
    rows = {}
    with path.open(newline='') as stream:
        for row in csv.DictReader(stream):
            if None in row or any(value is None for value in row.values()):
                continue                      # a torn row: flown again on resume
            rows.pop(row['scenario_id'], None)
            rows[row['scenario_id']] = row
    return list(rows.values())


def comparable_rows(rows: Iterable[dict]) -> list:
    """Return rows sorted by scenario id without the columns that differ between runs."""
    kept = []
    for row in sorted(rows, key=lambda r: r['scenario_id']):
        row = {k: v for k, v in row.items() if k not in NONDETERMINISTIC_COLUMNS}
        if row.get('extra'):
            extra = json.loads(row['extra'])
            row['extra'] = {k: v for k, v in extra.items()
                            if 'compute' not in k and 'wall' not in k}
        kept.append(row)
    return kept


def as_bool(text: str) -> bool:
    """Return a table cell written by _cell as a bool."""
    return text.strip().lower() in ('true', '1')


def as_float(text: str) -> float:
    """Return a table cell as a float (empty: NaN)."""
    try:
        return float(text)
    except ValueError:
        return math.nan


def extra_fields(row: dict) -> dict:
    """Return the row's extra fields (those beyond RESULT_COLUMNS), parsed."""
    return json.loads(row['extra']) if row.get('extra') else {}
