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

"""The demo's depth and attitude (#29): odometry rows, trajectory.csv, tilt and depth error."""

import csv
import math
from pathlib import Path

from auv_fault_recovery.core.model import dynamics, load_default_vehicle
from auv_fault_recovery.core.recovery.closed_loop import attitude_figures
from auv_fault_recovery.core.sim import initial_state
from auv_fault_recovery.demo import analysis, attitude, report_files, summary
import numpy as np
import pytest

VEHICLE = load_default_vehicle()


def _odometry_msg(state: np.ndarray, seconds: float = 12.5):
    from auv_fault_recovery.conversions import state_to_odometry
    from builtin_interfaces.msg import Time
    return state_to_odometry(state, Time(sec=int(seconds), nanosec=int(seconds % 1 * 1e9)))


@pytest.mark.ros
@pytest.mark.parametrize('axis, name', [(1, 'roll'), (2, 'pitch'), (3, 'yaw')])
def test_an_odometry_row_has_the_depth_and_the_frd_in_ned_angles(axis: int, name: str) -> None:
    # A rotation of +10 deg about one body axis (x forward, y starboard, z down), written as a
    # quaternion (w, x, y, z) by hand: it is that angle, the others zero.
    half = math.radians(10.0) / 2
    state = initial_state(VEHICLE, position=(1.0, -2.0, 5.5), velocity=(0.3, -0.1, 0, 0, 0, 0))
    state[dynamics.STATE_QUATERNION] = 0.0
    state[3], state[3 + axis] = math.cos(half), math.sin(half)
    row = attitude.odometry_row(_odometry_msg(state))
    assert len(row) == len(attitude.ODOMETRY_FIELDS)
    values = dict(zip(attitude.ODOMETRY_FIELDS, row))
    assert values['sim_s'] == pytest.approx(12.5)
    assert (values['x'], values['y'], values['z'], values['u'], values['v']) == \
        pytest.approx((1.0, -2.0, 5.5, 0.3, -0.1))
    for angle in ('roll', 'pitch', 'yaw'):
        assert values[angle] == pytest.approx(math.radians(10.0) if angle == name else 0.0,
                                              abs=1e-12), angle


@pytest.mark.ros
def test_an_odometry_row_of_a_bad_quaternion_keeps_the_position_without_angles() -> None:
    state = initial_state(VEHICLE, position=(0.5, 0.0, 4.0), euler=(0.1, 0.2, 0.3))
    assert attitude.odometry_row(_odometry_msg(state))[6:] == pytest.approx((0.1, 0.2, 0.3))
    state[dynamics.STATE_QUATERNION] = (0.5, 0.0, 0.0, 0.0)      # not of unit length
    row = attitude.odometry_row(_odometry_msg(state))
    assert row[1:4] == pytest.approx((0.5, 0.0, 4.0))
    assert all(math.isnan(a) for a in row[6:])


def _flight(times: np.ndarray) -> tuple:
    """Return (odometry rows, true states) of a made-up flight that rolls, pitches and sinks."""
    euler = np.stack([0.2 * np.sin(0.3 * times), -0.25 * np.sin(0.5 * times),
                      0.1 * times], axis=1)
    depth = 5.0 + 0.3 * np.sin(0.2 * times)
    states = np.array([initial_state(VEHICLE, position=(0.1 * t, 0.0, z), euler=tuple(e))
                       for t, z, e in zip(times, depth, euler)])
    rows = [(t, 0.1 * t, 0.0, z, 0.1, 0.0, *e) for t, z, e in zip(times, depth, euler)]
    return rows, states


def test_the_tilt_and_the_depth_error_are_the_campaigns_figures() -> None:
    times = np.arange(0.0, 40.0, 0.1)
    rows, states = _flight(times)
    tilt, depth = attitude.tilt_and_depth(rows, 4.5, 5.0)
    assert (tilt, depth) == pytest.approx(attitude_figures(times, states, 4.5, 5.0), rel=1e-9)
    assert tilt == pytest.approx(np.degrees(0.25), rel=1e-3)        # the pitch's amplitude
    # Before the fault and after the end do not count; from 5 to 5.5 s the roll is the larger.
    window = (times >= 5.0 - 1e-9) & (times <= 5.5)
    roll = np.degrees(np.abs([r[6] for r in rows])[window]).max()
    assert roll > np.degrees(np.abs([r[7] for r in rows])[window]).max()
    assert attitude.tilt_and_depth(rows, 5.0, 5.0, to_s=5.5) == pytest.approx(
        (roll, np.abs(np.array([r[3] for r in rows])[window] - 5.0).max()))
    # Without angles (a row of the earlier layout) only the depth counts.
    tilt, depth = attitude.tilt_and_depth([r[:6] for r in rows], 4.5, 5.0)
    assert math.isnan(tilt) and depth == pytest.approx(attitude_figures(times, states, 4.5,
                                                                        5.0)[1])
    assert all(math.isnan(v) for v in attitude.tilt_and_depth(rows, 50.0, 5.0))


def test_trajectory_csv_keeps_its_first_columns_and_adds_depth_and_angles(tmp_path) -> None:
    rows, _ = _flight(np.arange(0.0, 3.0, 0.5))
    written = attitude.trajectory_rows(rows)
    assert list(written[0]) == list(attitude.TRAJECTORY_COLUMNS)
    assert attitude.TRAJECTORY_COLUMNS[:3] == ('sim_s', 'x_m', 'y_m')
    assert written[4]['roll_deg'] == pytest.approx(math.degrees(rows[4][6]))
    assert written[4]['pitch_deg'] == pytest.approx(math.degrees(rows[4][7]))
    assert written[4]['yaw_deg'] == pytest.approx(math.degrees(rows[4][8]))
    assert written[4]['z_m'] == rows[4][3]
    report_files.write_report(tmp_path, {'odometry': rows, 'goal': [5.0, 0.0, 5.0]}, {}, {},
                              None, figures=False)
    with open(Path(tmp_path) / 'trajectory.csv') as handle:
        table = list(csv.DictReader(handle))
    assert list(table[0]) == list(attitude.TRAJECTORY_COLUMNS) and len(table) == len(rows)
    assert float(table[3]['pitch_deg']) == pytest.approx(math.degrees(rows[3][7]))
    # Rows without the angles (an earlier record) still write, with nan angles.
    assert math.isnan(attitude.trajectory_rows([r[:6] for r in rows])[0]['roll_deg'])


def test_the_result_reports_the_tilt_and_depth_error_from_the_fault_to_the_end() -> None:
    # A fault never isolated: the nominal controller flies on to 64.5 s. A large roll before
    # the fault (2 s) and after the end (66 s) is no part of the flight after the fault.
    def row(t: float) -> tuple:
        roll = 0.5 if t in (2.0, 66.0) else 0.0
        pitch = 0.1 if t == 30.0 else 0.0
        z = 5.25 if t == 40.0 else 5.0
        return (t, min(0.2 * t, 4.9), 0.0, z, 0.0, 0.0, roll, pitch, 0.0)
    odometry = [row(t) for t in np.arange(0.0, 70.0, 0.5)]
    record = {'goal': [5.0, 0.0, 5.0], 'start': [0.0, 0.0, 5.0], 'fault_injected_s': 4.5,
              'odometry': odometry, 'faults': [], 'plans': [], 'statuses': [], 'modes': [],
              'failure': None, 'unisolated_end_s': 64.5}
    result = analysis.analyse_run(record)
    assert result['max_tilt_deg'] == pytest.approx(math.degrees(0.1))
    assert result['depth_error_m'] == pytest.approx(0.25)
    assert result['depth_reference_m'] == 5.0
    assert summary.result_line(result).endswith(' fallback=none max_tilt_deg=5.73 '
                                                'depth_error_m=0.250')
