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
The demo's report files: results.json, plan.json, the CSV files and the figures, in one folder.

results.json holds the options, the scenario, every node's parameters, the seeds, the run's
events and result, the plan (without its setpoints), the recomputation check and the comparison
(with the conditions it was computed under); comparison.csv the comparison rows, candidates.csv
the node's table, trajectory.csv the recorded odometry (sim s, x, y, then z, m NED, and roll,
pitch, yaw, deg: attitude.py); the figures are figures.py's. The report folder's logs/ (the
node logs) is written by processes.py.
"""

import csv
import dataclasses
import json
import math
from pathlib import Path
from typing import Any, Sequence

from auv_fault_recovery.demo.analysis import recovery_plan
from auv_fault_recovery.demo.attitude import TRAJECTORY_COLUMNS, trajectory_rows
from auv_fault_recovery.demo.comparison import Analysis
from auv_fault_recovery.demo.figures import figure_closed_loop, figure_commands, \
    figure_comparison, figure_final_positions, figure_paths
from auv_fault_recovery.demo.summary import COMPARISON_COLUMNS, markdown_table
import numpy as np


def write_csv(path: Path, rows: Sequence[dict], keys: Sequence[str] | None = None) -> None:
    """Write rows (dicts) to a CSV file; keys default to the first row's."""
    rows = list(rows)
    keys = list(keys if keys is not None else (rows[0].keys() if rows else []))
    with open(path, 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=keys, extrasaction='ignore')
        writer.writeheader()
        for row in rows:
            writer.writerow(row)


def to_jsonable(value: Any) -> Any:
    """Return value with numpy types, tuples, dataclasses, non-finite floats JSON-friendly."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return to_jsonable(dataclasses.asdict(value))   # e.g. the options' InjectedFaults
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        number = float(value)
        return number if math.isfinite(number) else None
    return value


def _event_times(record: dict, result: dict) -> dict:
    events = {'fault_injected': record.get('fault_injected_s'),     # the first of the set
              'fault_detected': record.get('fault_detected_s'),
              'plan_start': result.get('plan_start_s'),
              'end': result.get('plan_end_s', result.get('mission_end_s'))}
    return {k: float(v) for k, v in events.items() if v is not None and math.isfinite(v)}


def _replan_starts(record: dict) -> list:
    """Return the sim times at which the plans after the recovery plan took over."""
    chosen = recovery_plan(record)
    if chosen is None:
        return []
    later = [plan for _, wall, plan in record.get('plans', []) if wall > chosen[1]]
    return [float(plan['start_time_s']) for plan in later if 'start_time_s' in plan]


def _transitions(statuses: Sequence) -> list:
    """Return the status changes: [{'sim_s', 'state', 'reason'}] without the repeats."""
    changes = []
    for sim, _, status in statuses:
        state = status.get('state')
        if not changes or changes[-1]['state'] != state:
            changes.append({'sim_s': sim, 'state': state, 'reason': status.get('reason')})
    return changes


def write_report(output: Path, record: dict, result: dict, options: dict,
                 analysis: Analysis | None, figures: bool = True) -> list:
    """
    Write results.json, plan.json, the CSV files and (figures) the figures; return the names.

    results.json holds the options, the scenario, every node's parameters, the seeds, the run's
    events and result, the plan (without its setpoints), the recomputation check and the
    comparison; comparison.csv the comparison rows, candidates.csv the node's table,
    trajectory.csv the recorded odometry (attitude.TRAJECTORY_COLUMNS: sim s, x, y, z m, roll,
    pitch, yaw deg).
    """
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    files: list = []
    recovery = record.get('recovery_parameters', {})
    mock = record.get('mock_parameters', {})
    odometry = np.array([row[:3] for row in record.get('odometry', [])], dtype=float)
    results: dict = {
        'options': {k: (str(v) if isinstance(v, Path) else v) for k, v in options.items()},
        'scenario': {'start': record.get('start'), 'goal': record.get('goal'),
                     'mission_start_s': record.get('mission_start_s'),
                     'fault_injected_s': record.get('fault_injected_s'),
                     'fault_request': record.get('fault_request'),
                     'injected_faults': record.get('injected_faults'),
                     'ros_domain_id': record.get('ros_domain_id'),
                     'node_arguments': record.get('node_arguments')},
        'recovery_parameters': recovery, 'mock_parameters': mock,
        'monitor_parameters': record.get('monitor_parameters', {}),
        'seeds': {'recovery_node': recovery.get('seed'), 'mock_vehicle_node': mock.get('seed'),
                  'noisy_runs_and_comparison': recovery.get('seed')},
        'failure': record.get('failure'), 'exit_codes': record.get('exit_codes'),
        'timing': {k: record.get(k) for k in ('startup_wall_s', 'run_wall_s', 'clock_rate')},
        'fault_reports': [{'sim_s': sim, 'faults': [f.kind(i) for i in range(f.thruster_count)],
                           'efficiency': list(f.efficiency)}
                          for sim, _, f in record.get('faults', [])],
        'control_modes': [{'sim_s': sim, 'mode': mode} for sim, mode in record.get('modes', [])],
        'status_transitions': _transitions(record.get('statuses', [])),
        'plans_received': len(record.get('plans', [])),
        'result': result,
    }
    if len(odometry):
        write_csv(output / 'trajectory.csv', trajectory_rows(record['odometry']),
                  TRAJECTORY_COLUMNS)
        files.append('trajectory.csv')
    if analysis is not None:
        plan = analysis.plan
        results['plan'] = {k: v for k, v in plan.items() if k != 'setpoints'}
        results['noiseless_final_error_m'] = analysis.noiseless_errors
        with open(output / 'plan.json', 'w') as handle:
            json.dump(to_jsonable(plan), handle)
        write_csv(output / 'candidates.csv', plan.get('candidates', []))
        files += ['plan.json', 'candidates.csv']
    if analysis is not None and analysis.runs is not None:
        results['recomputed_candidates'] = {
            'max_deviation_from_plan_table': analysis.deviation,
            'selected_rank': analysis.runs.table.selected_candidate.rank,
            'rows': [c.as_row() for c in analysis.runs.table.candidates]}
    if analysis is not None and analysis.rows is not None:
        setup = analysis.setup
        results['comparison'] = {
            'rows': analysis.rows, 'runs': int(recovery['noise_runs']),
            'noise_std': analysis.comparison_noise_std, 'noise_seed': analysis.seed,
            'noise': 'core.rollout.command_noise(setup, runs, noise_std, noise_seed): the same '
                     "sequences for (a)-(d), at the mock vehicle's command_noise_std",
            'conditions': analysis.conditions.as_dict(),
            'physics': "the mock vehicle's: damping and thrust scaled, its current, the "
                       'injected fault; the controllers compute on the nominal model',
            'as_flown': 'row (e): the odometry from the plan start to the end of the recovery, '
                        'one run (n = 1)',
            'notes': list(analysis.notes),
            'start': 'the plan start state (recovery/plan start_state), time 0 = plan start',
            'horizon_s': setup.horizon, 'dt_s': setup.dt, 'tolerance_m': setup.tolerance,
            'near_m': analysis.near,
            'time_to_near': 'first time within near_m of the target; T if never',
            'final_error_p95': 'numpy.percentile(..., 95), linear interpolation',
            'markdown': markdown_table(analysis.rows, COMPARISON_COLUMNS)}
        write_csv(output / 'comparison.csv', analysis.rows)
        files.append('comparison.csv')
    events = _event_times(record, result)
    if figures and analysis is not None and analysis.runs is not None:
        setup, runs, plan = analysis.setup, analysis.runs, analysis.plan
        vehicle = setup.vehicle
        selected = int(plan['selected_rank'])
        figure_final_positions(output / 'fig3_final_positions.png', runs, setup.target,
                               selected, setup.tolerance, analysis.near,
                               float(recovery['noise_std']))
        figure_paths(output / 'fig4_paths.png', runs, setup.start, setup.target, selected,
                     setup.tolerance, analysis.near)
        figure_commands(output / 'fig5_commands.png', np.array(plan['setpoints']), setup.dt,
                        vehicle.thruster_names, setup.driven, vehicle.command_min,
                        vehicle.command_max)
        files += ['fig3_final_positions.png', 'fig4_paths.png', 'fig5_commands.png']
        if analysis.rows is not None:
            figure_comparison(output / 'comparison.png', analysis.rows, analysis.paths,
                              setup.start, setup.target, analysis.near, setup.tolerance)
            files.append('comparison.png')
    if figures and len(odometry):
        predicted = None
        if record.get('path'):
            predicted = np.array(record['path'])
        elif analysis is not None and analysis.runs is not None:
            predicted = analysis.runs.noiseless_paths[int(analysis.plan['selected_rank']) - 1]
        offset = record.get('mission_start_s')
        figure_closed_loop(output / 'closed_loop.png', odometry, events, record['goal'],
                           predicted, float(recovery.get('near_m', 0.2)),
                           float(recovery.get('tolerance_m', 0.02)),
                           float(offset) if offset is not None else 0.0,
                           replan_starts=_replan_starts(record))
        files.append('closed_loop.png')
    with open(output / 'results.json', 'w') as handle:
        json.dump(to_jsonable(results), handle, indent=1)
    return ['results.json'] + files
