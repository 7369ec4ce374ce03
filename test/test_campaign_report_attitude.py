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

"""The campaign report's tilt and depth error (#29): per method and per class, from the rows."""

import json

from auv_fault_recovery.campaign.report import attitude_by_class, class_attitude_lines, \
    method_summary, write_report
from auv_fault_recovery.campaign.results import make_row
import numpy as np
import pytest

DEAD = 'dead/rest/nominal'
STUCK = 'stuck/rest/nominal'


def row(method: str, scenario_class: str, tilt: float | None, depth: float | None,
        feasible: bool = True) -> dict:
    """Return a table row as the runner writes it, with the flight's tilt and depth error."""
    result = {'final_error_m': 0.05, 'time_to_near_s': 10.0, 'reached': True,
              'feasible': feasible, 'replans': 0, 'strategy': method, 'compute_s': 0.5,
              'error': '', 'cpu_s': 1.0, 'max_tilt_deg': tilt, 'max_depth_error_m': depth}
    fields = {'scenario_id': f'{scenario_class}-{method}-{tilt}-{depth}-{feasible}',
              'scenario_class': scenario_class, 'method': method, 'thruster': '0',
              'fault_type': 'dead', 'goal_x': '3', 'goal_y': '0', 'seed': '0',
              'start': 'rest', 'overrides': '{}'}
    return make_row(fields, result, task_s=1.0, worker='w')


def _rows() -> list:
    dead_tilts = [2.0, 4.0, 6.0, 8.0, 30.0]
    rows = [row('recovery', DEAD, t, 0.01 * t) for t in dead_tilts]
    rows += [row('recovery', STUCK, 3.0, 0.2), row('recovery', STUCK, 5.0, 0.4)]
    rows += [row('reallocation', DEAD, 1.0, 0.05), row('reallocation', DEAD, None, None)]
    rows.append(row('recovery', DEAD, 90.0, 9.0, feasible=False))     # not flown: left out
    return rows


def test_the_summary_gives_the_tilt_and_depth_p95_of_each_method() -> None:
    summary = method_summary(_rows())
    tilts = [2.0, 4.0, 6.0, 8.0, 30.0, 3.0, 5.0]
    assert summary['recovery']['max_tilt_deg_p95'] == pytest.approx(np.percentile(tilts, 95))
    assert summary['recovery']['depth_error_m_p95'] == pytest.approx(
        np.percentile([0.02, 0.04, 0.06, 0.08, 0.3, 0.2, 0.4], 95))
    # A flight that reports neither (an empty cell) is left out of the percentile.
    assert summary['reallocation']['max_tilt_deg_p95'] == pytest.approx(1.0)


def test_the_per_class_figures_are_the_p95_of_the_classs_flights() -> None:
    cells = attitude_by_class(_rows())
    assert cells[(DEAD, 'recovery')] == pytest.approx(
        (np.percentile([2.0, 4.0, 6.0, 8.0, 30.0], 95),
         np.percentile([0.02, 0.04, 0.06, 0.08, 0.3], 95)))
    assert cells[(STUCK, 'recovery')] == pytest.approx((4.9, 0.39))
    assert (STUCK, 'reallocation') not in cells
    lines = class_attitude_lines(_rows(), ['reallocation', 'recovery'])
    assert lines[0] == '| class | reallocation | recovery |'
    assert lines[2] == '| dead/rest/nominal | 1.0 deg · 0.050 m | 25.6 deg · 0.256 m |'
    assert lines[3] == '| stuck/rest/nominal |  | 4.9 deg · 0.390 m |'
    # Rows of a table without the figures (an earlier results.csv): no table at all.
    assert class_attitude_lines([row('recovery', DEAD, None, None)], ['recovery']) == []


def test_the_report_shows_the_tilt_and_depth_columns(tmp_path) -> None:
    text = write_report(_rows(), tmp_path).read_text().splitlines()
    header = next(line for line in text if line.startswith('| method |'))
    columns = [cell.strip() for cell in header.strip('|').split('|')]
    tilt, depth = columns.index('tilt p95 (deg)'), columns.index('depth error p95 (m)')
    # After the final error's p95, before the CPU: the columns before them keep their places.
    assert columns[tilt - 1:depth + 2] == ['p95 (m)', 'tilt p95 (deg)', 'depth error p95 (m)',
                                           'CPU p50 (s)']
    assert columns[:5] == ['method', 'scenarios', 'success', 'held', 'by arrival']
    recovery = next(line for line in text if line.startswith('| recovery |'))
    cells = [cell.strip() for cell in recovery.strip('|').split('|')]
    assert len(cells) == len(columns)
    summary = method_summary(_rows())['recovery']
    assert cells[tilt] == f'{summary["max_tilt_deg_p95"]:.1f}'
    assert cells[depth] == f'{summary["depth_error_m_p95"]:.3f}'
    start = text.index(next(line for line in text if line.startswith('## Tilt and depth')))
    assert text[start + 2:start + 6] == class_attitude_lines(_rows(),
                                                             ['reallocation', 'recovery'])
    written = json.loads((tmp_path / 'summary.json').read_text())
    assert written['methods']['recovery']['max_tilt_deg_p95'] == \
        pytest.approx(summary['max_tilt_deg_p95'])
    # Without the figures the columns stay, empty, and the per-class table is left out.
    plain = write_report([row('recovery', DEAD, None, None)], tmp_path / 'plain').read_text()
    assert '| tilt p95 (deg) | depth error p95 (m) |' in plain
    assert '## Tilt and depth' not in plain


def test_the_upright_share_counts_the_flights_that_did_not_roll_over() -> None:
    from auv_fault_recovery.campaign.report import UPRIGHT_TILT_DEG
    rows = _rows() + [row('recovery', STUCK, 170.0, 1.0),
                      row('recovery', STUCK, UPRIGHT_TILT_DEG, 0.1)]
    summary = method_summary(rows)
    # Nine flown recovery flights report a tilt; one rolled over (the infeasible row is not
    # flown, the one exactly at the limit is upright).
    assert summary['recovery']['upright'] == pytest.approx(8 / 9)
    assert summary['reallocation']['upright'] == 1.0      # of the one that reports a tilt
    assert np.isnan(method_summary([row('none', DEAD, None, None)])['none']['upright'])
