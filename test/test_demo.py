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
The demo: end to end once (recovery_demo as a subprocess), and its report helpers on their own.

The end-to-end test takes about a minute; select it with `-k demo_end_to_end`, skip it with
`-m "not ros"` (the helper tests need no ROS).
"""

import contextlib
import csv
import json
import math
import os
from pathlib import Path
import re
import subprocess

from auv_fault_recovery import demo
from auv_fault_recovery.core.model import FaultState, load_default_vehicle
from auv_fault_recovery.core.planning import plan_recovery, PlannerSettings, SearchSettings
from auv_fault_recovery.core.sim import command_noise, initial_state, RolloutSetup
from auv_fault_recovery.demo import analysis, attitude, comparison, figures, mission, \
    processes, report_files, scenario, summary
import numpy as np
import pytest
from repo_paths import console_script

RESULT = re.compile(r'^RESULT reached=(true|false) final_error_m=(\S+) detect_s=(\S+) '
                    r'plan_s=(\S+) selected=(\S+) isolated=(true|false) faults=(\S+) '
                    r'infeasible=(true|false) fallback=(\S+) max_tilt_deg=(\S+) '
                    r'depth_error_m=(\S+)$')
DEMO_TIMEOUT_S = 900.0
FIGURES = ('fig3_final_positions.png', 'fig4_paths.png', 'fig5_commands.png',
           'closed_loop.png', 'comparison.png')
VEHICLE = load_default_vehicle()


@pytest.mark.ros
def test_demo_end_to_end(tmp_path: Path) -> None:
    output = tmp_path / 'report'
    # The environment of the session (conftest.py): LOCALHOST discovery and its domain id.
    process = subprocess.run(
        [str(console_script('recovery_demo')), '--output', str(output), '--rtf', '4'],
        env=os.environ.copy(), capture_output=True, text=True, timeout=DEMO_TIMEOUT_S)
    log = f'stdout:\n{process.stdout[-6000:]}\nstderr:\n{process.stderr[-3000:]}'
    lines = process.stdout.strip().splitlines()
    assert lines, log
    match = RESULT.match(lines[-1])
    assert match, log
    reached, final_error, detect_s, plan_s, selected, isolated, faults, infeasible, fallback, \
        tilt, depth_error = match.groups()
    assert process.returncode == 0, log
    assert reached == 'true' and isolated == 'true', log
    assert (faults, infeasible, fallback) == ('surge_port:dead@4.5', 'false', 'none'), log
    assert float(final_error) <= analysis.REACH_TOLERANCE_M
    assert 0.0 < float(detect_s) < mission.DETECT_TIMEOUT_S
    assert float(plan_s) > 0.0

    # The progress went through the phases in order (plain lines: stdout is not a TTY).
    progress = [line for line in lines if line.startswith('sim ')]
    phases = [next((i for i, line in enumerate(progress) if word in line), None)
              for word in ('nominal', 'executing', 'done')]
    assert None not in phases and phases == sorted(phases), log
    for section in ('== Summary', 'alpha sweep', 'selected (alpha', 'comparison over the same'):
        assert section in process.stdout, section

    for name in FIGURES:
        assert (output / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n', name
    results = json.loads((output / 'results.json').read_text())
    assert results['result']['reached'] is True
    assert results['result']['selected'] == int(selected)
    assert results['seeds']['recovery_node'] == 0
    assert results['mock_parameters']['command_noise_std'] > 0.0
    assert results['recomputed_candidates']['max_deviation_from_plan_table'] <= 1e-9
    rows = results['comparison']['rows']
    assert [row['key'] for row in rows] == ['a', 'b', 'c', 'd', 'e']
    for row in rows[:4]:
        assert row['runs'] == results['recovery_parameters']['noise_runs']
    # (a) flies on as if nothing broke: the dead thruster's yaw moment takes it off the goal.
    assert rows[0]['final_error_mean_m'] > 0.5 and rows[0]['share_within_near'] == 0.0
    assert rows[3]['rank'] == int(selected)
    # (e) is the run itself: its final error is the RESULT line's.
    assert rows[4]['runs'] == 1
    assert rows[4]['final_error_mean_m'] == pytest.approx(float(final_error), abs=5e-4)
    assert results['comparison']['conditions']['command_noise_std'] == \
        results['mock_parameters']['command_noise_std']
    with open(output / 'comparison.csv') as handle:
        assert [row['key'] for row in csv.DictReader(handle)] == ['a', 'b', 'c', 'd', 'e']
    # Depth and attitude (#29): trajectory.csv has them, and RESULT's figures are its own,
    # from the fault to the end of the recovery: the Girona 500 stays level and at depth.
    with open(output / 'trajectory.csv') as handle:
        trajectory = list(csv.DictReader(handle))
    assert list(trajectory[0]) == list(attitude.TRAJECTORY_COLUMNS)
    start, end = results['scenario']['fault_injected_s'], results['result']['plan_end_s']
    flight = [{k: float(v) for k, v in row.items()} for row in trajectory
              if start - 1e-9 <= float(row['sim_s']) <= end]
    assert float(tilt) == pytest.approx(max(max(abs(r['roll_deg']), abs(r['pitch_deg']))
                                            for r in flight), abs=5e-3)
    assert float(depth_error) == pytest.approx(max(abs(r['z_m'] - 5.0) for r in flight),
                                               abs=5e-4)
    assert 0.0 < float(tilt) < 10.0 and 0.0 < float(depth_error) < 0.3, log
    assert results['result']['max_tilt_deg'] == pytest.approx(float(tilt), abs=5e-3)
    assert 'attitude and depth from the first fault to the end' in process.stdout


# Report helpers, without ROS -----------------------------------------------------------

def _straight_paths(final_distances, steps: int = 10) -> np.ndarray:
    """Return paths from (0, 0) straight to (target_x - d, 0): target (1, 0)."""
    paths = []
    for d in final_distances:
        x = np.linspace(0.0, 1.0 - d, steps + 1)
        paths.append(np.stack([x, np.zeros_like(x)], axis=1))
    return np.array(paths)


def test_outcome_metrics_of_known_paths() -> None:
    distances = [0.01, 0.1, 0.3, 0.5]
    metrics = comparison.outcome_metrics(_straight_paths(distances), (1.0, 0.0),
                                         tolerance=0.02, near=0.2, dt=0.5)
    assert metrics['runs'] == 4
    assert metrics['final_error_mean_m'] == pytest.approx(np.mean(distances))
    assert metrics['final_error_p95_m'] == pytest.approx(np.percentile(distances, 95))
    assert metrics['final_error_max_m'] == pytest.approx(0.5)
    assert metrics['share_within_tolerance'] == 0.25
    assert metrics['share_within_near'] == 0.5
    assert metrics['share_ever_near'] == 0.5
    # The two that get within 0.2 m do so at the sample where x >= 0.8; the others count T.
    horizon = 10 * 0.5
    first = []
    for d in distances[:2]:
        x = np.linspace(0.0, 1.0 - d, 11)
        first.append(np.argmax(1.0 - x <= 0.2) * 0.5)
    assert metrics['time_to_near_mean_s'] == pytest.approx(np.mean(first + [horizon] * 2))
    with pytest.raises(ValueError):
        comparison.outcome_metrics(np.zeros((3, 5)), (1.0, 0.0), 0.02, 0.2, 0.1)


def test_tables_print_every_row_and_dash_for_missing() -> None:
    rows = [{'label': 'first', 'value': 1.5}, {'label': 'second', 'value': math.nan}]
    columns = (('name', 'label', ''), ('value', 'value', '.2f'))
    text = summary.format_table(rows, columns).splitlines()
    assert len(text) == 4 and 'name' in text[0] and '1.50' in text[2]
    assert text[3].split()[-1] == '-'
    markdown = summary.markdown_table(rows, columns).splitlines()
    assert markdown[0] == '| name | value |' and markdown[2] == '| first | 1.50 |'
    assert markdown[3] == '| second | - |'


def test_covariance_ellipse_is_the_95_percent_contour() -> None:
    covariance = np.array([[0.04, 0.01], [0.01, 0.02]])
    mean = np.array([3.0, -1.0])
    points = figures.covariance_ellipse(mean, covariance)
    offsets = points - mean
    quadratic = np.einsum('ij,jk,ik->i', offsets, np.linalg.inv(covariance), offsets)
    assert np.allclose(quadratic, figures.CHI2_95_2DOF)


def test_recovery_plan_is_the_first_after_the_last_fault_change() -> None:
    healthy = FaultState.healthy(5)
    dead = FaultState.with_dead(5, [0])
    record = {'faults': [(0.0, 1.0, healthy), (5.0, 2.0, dead), (6.0, 2.5, dead)],
              'plans': [(4.0, 1.5, {'id': 'stale'}), (7.0, 3.0, {'id': 'first'}),
                        (9.0, 4.0, {'id': 'replan'})]}
    assert analysis.recovery_plan(record)[2]['id'] == 'first'
    assert analysis.recovery_plan({'faults': record['faults'], 'plans': []}) is None
    # A stuck command refined after the last plan is no new fault set (the demo lost its plan,
    # and its result, to the monitor's refinement of a stuck sway command); a kind change is.
    partial = healthy.with_fault(4, kind='partial', value=0.46)
    stuck = healthy.with_fault(4, kind='stuck', value=0.30)
    refined = {'faults': [(0.0, 1.0, healthy), (5.0, 2.0, partial), (6.0, 2.5, stuck),
                          (9.5, 4.5, healthy.with_fault(4, kind='stuck', value=0.31))],
               'plans': [(5.5, 2.2, {'id': 'for partial'}), (7.0, 3.0, {'id': 'for stuck'}),
                         (9.0, 4.0, {'id': 'replan'})]}
    assert analysis.recovery_plan(refined)[2]['id'] == 'for stuck'


def test_result_line_format() -> None:
    line = summary.result_line({'reached': True, 'final_error_m': 0.1234, 'detect_s': 0.2,
                                'plan_s': 3.05, 'selected': 2, 'isolated': True,
                                'faults': ['surge_port:dead@4.5', 'sway:partial:0.5@9']})
    assert line == 'RESULT reached=true final_error_m=0.123 detect_s=0.200 plan_s=3.050 ' \
        'selected=2 isolated=true faults=surge_port:dead@4.5,sway:partial:0.5@9 ' \
        'infeasible=false fallback=none max_tilt_deg=nan depth_error_m=nan'
    match = RESULT.match(summary.result_line({'reached': False, 'final_error_m': math.nan}))
    assert match and match.groups() == ('false', 'nan', 'nan', 'nan', 'none', 'false', 'none',
                                        'false', 'none', 'nan', 'nan')
    line = summary.result_line({'reached': True, 'max_tilt_deg': 12.345, 'depth_error_m': 0.1})
    assert RESULT.match(line).groups()[-2:] == ('12.35', '0.100')


def test_a_usage_error_still_ends_with_the_result_line(capsys) -> None:
    assert demo.main(['--rtf', '0']) == 2
    captured = capsys.readouterr()
    assert '--rtf must be in' in captured.err
    assert RESULT.match(captured.out.strip().splitlines()[-1])


def test_options_reach_the_nodes() -> None:
    names = VEHICLE.thruster_names
    args = scenario.parse_args(['--thruster', 'sway', '--alpha', '0.25', '--rtf', '2',
                                '--noise', '0.03', '--recovery-param', 'n_top=3'], names)
    assert args.thruster_index == 4
    arguments = scenario.node_arguments(args)
    assert arguments['recovery_node']['alpha'] == '0.25'
    assert arguments['recovery_node']['n_top'] == '3'
    assert arguments['recovery_node']['use_sim_time'] == 'true'
    assert arguments['mock_vehicle_node']['real_time_factor'] == '2.0'   # a double, not 2
    assert arguments['mock_vehicle_node']['command_noise_std'] == '0.03'
    command = processes.node_command('recovery_node', arguments['recovery_node'])
    assert '--ros-args' in command and '-p' in command and 'alpha:=0.25' in command
    bad_options = (['--alpha', '2'], ['--thruster', 'rudder'],
                   ['--fault', 'partial', '--fault-value', '1.5'])
    for bad in bad_options:
        with pytest.raises(SystemExit):
            scenario.parse_args(bad, names)


LIMITS = (VEHICLE.command_min, VEHICLE.command_max)


def _specs(argv: list) -> list:
    args = scenario.parse_args(argv, VEHICLE.thruster_names, LIMITS)
    return [fault.spec(VEHICLE.thruster_names) for fault in args.faults]


def test_add_fault_builds_the_fault_list() -> None:
    # Without --add-fault the single fault is the fault, as before.
    assert _specs([]) == ['surge_port:dead@4.5']
    assert _specs(['--thruster', '4', '--fault', 'partial', '--fault-value', '0.5',
                   '--fault-time', '2']) == ['sway:partial:0.5@2']
    # With it the default single fault stays out; names or indices; @ after the goal, else
    # --fault-time.
    assert _specs(['--add-fault', 'surge_port:dead', '--add-fault', 'sway:partial:0.5@9']) == \
        ['surge_port:dead@4.5', 'sway:partial:0.5@9']
    assert _specs(['--fault-time', '3', '--add-fault', '1:stuck:-0.4',
                   '--add-fault', '2:inverted@0']) == \
        ['surge_starboard:stuck:-0.4@3', 'heave_bow:inverted@0']
    # A single-fault option given beside --add-fault adds that fault.
    assert _specs(['--thruster', 'heave_stern', '--add-fault', 'sway:dead@1']) == \
        ['heave_stern:dead@4.5', 'sway:dead@1']
    assert _specs(['--fault', 'inverted', '--add-fault', 'sway:dead']) == \
        ['surge_port:inverted@4.5', 'sway:dead@4.5']


@pytest.mark.parametrize('spec, message', [
    ('rudder:dead', "unknown thruster 'rudder'"),
    ('7:dead', 'thruster index 7 is out of range'),
    ('sway:burnt', "unknown fault kind 'burnt'"),
    ('sway:partial:1.5', 'partial fault needs VALUE (efficiency) in [0, 1]'),
    ('sway:stuck:0.9', 'within sway limits [-0.5, 0.5]'),
    ('sway:partial', 'a partial fault needs a VALUE'),
    ('sway:dead:0.5', 'a dead fault takes no VALUE'),
    ('sway:partial:half', "VALUE 'half' is not a number"),
    ('sway:dead@-1', 'SECONDS must be >= 0'),
    ('sway:dead@soon', "SECONDS 'soon' is not a number"),
    ('sway', 'is not THRUSTER:KIND[:VALUE][@SECONDS]'),
    ('sway:dead@', 'is not THRUSTER:KIND[:VALUE][@SECONDS]'),
])
def test_a_bad_add_fault_is_a_usage_error_saying_why(capsys, spec: str, message: str) -> None:
    with pytest.raises(SystemExit) as stop:
        scenario.parse_args(['--add-fault', spec], VEHICLE.thruster_names, LIMITS)
    assert stop.value.code == scenario.EXIT_USAGE
    assert message in capsys.readouterr().err


def test_a_thruster_failing_twice_is_a_usage_error(capsys) -> None:
    for argv in (['--add-fault', '0:dead', '--add-fault', 'surge_port:inverted'],
                 ['--thruster', 'sway', '--add-fault', '4:dead']):
        with pytest.raises(SystemExit):
            scenario.parse_args(argv, VEHICLE.thruster_names, LIMITS)
        assert 'fails twice' in capsys.readouterr().err
    # demo.main ends a usage error with the RESULT line and code 2, as any other.
    assert demo.main(['--add-fault', 'sway:burnt']) == scenario.EXIT_USAGE
    assert RESULT.match(capsys.readouterr().out.strip().splitlines()[-1])


def test_the_faults_reach_the_mock_vehicle_as_its_arrays() -> None:
    args = scenario.parse_args(['--add-fault', 'surge_port:dead', '--add-fault',
                                'sway:partial:0.5@9'], VEHICLE.thruster_names, LIMITS)
    request = mission.fault_request(args.faults, 100.0, VEHICLE.thruster_names)
    assert request == {'fault_thrusters': ['surge_port', 'sway'],
                       'fault_types': ['dead', 'partial'], 'fault_values': [0.0, 0.5],
                       'fault_start_times': [104.5, 109.0]}
    # The mock's own check takes what the demo sends (the same rules, fault_injection.py).
    from auv_fault_recovery import fault_injection
    faults = fault_injection.fault_list(request, VEHICLE.thruster_names, LIMITS)
    assert [(f.thruster, f.kind, f.value, f.start_s) for f in faults] == \
        [(0, 'dead', 0.0, 104.5), (4, 'partial', 0.5, 109.0)]
    [(at, first), (later, both)] = fault_injection.fault_events(faults, VEHICLE.thruster_count)
    assert (at, later) == (104.5, 109.0)
    assert first == FaultState.with_dead(VEHICLE.thruster_count, [0])
    assert both == first.with_fault(4, kind='partial', value=0.5)
    entries = mission.injected_faults(args.faults, 100.0, VEHICLE.thruster_names)
    assert [(e['name'], e['sim_s']) for e in entries] == [('surge_port', 104.5), ('sway', 109.0)]


def _synthetic_run(tmp_path: Path) -> tuple:
    """Return (record, result, plan) of a run made up from a small core plan (no ROS)."""
    n = VEHICLE.thruster_count
    faults = FaultState.with_dead(n, [0])
    start = initial_state(VEHICLE, position=(0.0, 0.0, 5.0),
                          velocity=(0.2, 0.0, 0.0, 0.0, 0.0, 0.0))
    setup = RolloutSetup(VEHICLE, faults, tuple(start), (2.0, 0.0), horizon=10.0)
    settings = PlannerSettings(search=SearchSettings(max_generations=5, seed=1), top_n=3,
                               noise_runs=4, noise_seed=1, threads=1)
    plan = plan_recovery(setup, settings)
    payload = {'start_time_s': 12.0, 'dt_s': setup.dt, 'horizon_s': setup.horizon,
               'fourier_order': setup.basis_order, 'target': list(setup.target),
               'thrusters': list(VEHICLE.thruster_names), 'driven': list(setup.driven),
               'start_state': list(setup.start), 'setpoints': plan.setpoints.tolist(),
               **plan.summary()}
    payload = json.loads(json.dumps(report_files.to_jsonable(payload)))
    odometry = [(t, 0.2 * t, 0.0, 5.0, 0.2, 0.0) for t in np.arange(0.0, 22.0, 0.5)]
    record = {
        'goal': [2.0, 0.0, 5.0], 'start': [0.0, 0.0, 5.0], 'mission_start_s': 0.0,
        'fault_injected_s': 10.0, 'fault_detected_s': 10.2, 'odometry': odometry,
        'faults': [(0.0, 0.0, FaultState.healthy(n)), (10.2, 1.0, faults)],
        'plans': [(11.0, 2.0, payload)], 'statuses': [(11.0, 2.0, {'state': 'executing'})],
        'modes': [(0.0, 'nominal')], 'path': None,
        'recovery_parameters': {'velocity_weight': setup.velocity_weight,
                                'tolerance_m': setup.tolerance, 'near_m': settings.near_m,
                                'noise_runs': settings.noise_runs,
                                'noise_std': settings.noise_std, 'seed': 1,
                                'covariance_metric': 'product', 'vehicle_config': ''},
        'mock_parameters': {'command_noise_std': 0.02, 'seed': 1},
        'fault_request': {'fault_thruster': 0, 'fault_type': 'dead', 'fault_value': 0.0}}
    result = {'reached': True, 'plan_start_s': 12.0, 'plan_end_s': 22.0}
    return record, result, plan


def test_report_from_a_plan_recomputes_the_node_table_and_compares(tmp_path: Path) -> None:
    record, result, plan = _synthetic_run(tmp_path)
    report = comparison.analyse_plan(record, jobs=1)
    assert report.deviation <= 1e-12     # the recomputation is the planner's own runs
    assert report.runs.table.selected_candidate.rank == plan.selected_rank
    names = [row['name'] for row in report.rows]
    assert names == [name for _, name, _ in comparison.METHODS[:4]]
    # (c) and (d) fly the same noise: when rank 1 is selected they are the same row.
    noise = command_noise(report.setup, 4, 0.02, 1)
    top = comparison.policy_paths(report.setup, report.thetas[0], noise)
    assert np.array_equal(top, report.paths['de_top1'])
    assert report.paths['no_recovery'].shape == report.paths['reallocation'].shape == \
        (4, report.setup.steps + 1, 2)
    files = report_files.write_report(tmp_path, record, result, {'seed': 1}, report)
    for name in FIGURES + ('results.json', 'comparison.csv', 'candidates.csv', 'plan.json',
                           'trajectory.csv'):
        assert name in files and (tmp_path / name).stat().st_size > 0, name
    results = json.loads((tmp_path / 'results.json').read_text())
    assert [row['key'] for row in results['comparison']['rows']] == ['a', 'b', 'c', 'd']
    assert results['comparison']['noise_std'] == 0.02
    assert 'selected_rank' in results['plan'] and 'setpoints' not in results['plan']
    reason = summary.selection_reason(report.plan, report.noiseless_errors, report.near)
    assert f'rank {plan.selected_rank} of' in reason


def test_reallocation_uses_processes_like_one(tmp_path: Path) -> None:
    record, _, _ = _synthetic_run(tmp_path)
    report = comparison.analyse_plan(record, comparison=False)
    setup = report.setup.with_changes(horizon=2.0)
    noise = command_noise(setup, 4, 0.02, 3)
    one = comparison.feedback_paths(setup, 5.0, noise, reallocate=True, jobs=1)
    two = comparison.feedback_paths(setup, 5.0, noise, reallocate=True, jobs=2)
    assert np.array_equal(one, two)


def test_every_row_sees_the_same_odometry_noise(tmp_path: Path) -> None:
    # With the mock's sensor noise every row's controller sees a noisy odometry: the paths
    # move away from the true-state ones, the same run sees the same sequence whatever the
    # split over processes, and the open-loop rows go through the same loop (their depth hold
    # reads the odometry), no longer the kernel.
    record, _, plan = _synthetic_run(tmp_path)
    setup = comparison.analyse_plan(record, comparison=False).setup.with_changes(horizon=3.0)
    noise = command_noise(setup, 4, 0.02, 3)
    sensed = comparison.RunConditions(sensor_noise=(0.01, 0.002, 0.005, 0.002))
    clean = comparison.feedback_paths(setup, 5.0, noise, True)
    one = comparison.feedback_paths(setup, 5.0, noise, True, 1, sensed, seed=3)
    two = comparison.feedback_paths(setup, 5.0, noise, True, 2, sensed, seed=3)
    assert np.array_equal(one, two)
    assert np.max(np.abs(one - clean)) > 1e-4
    assert not np.array_equal(one, comparison.feedback_paths(setup, 5.0, noise, True, 1, sensed,
                                                             seed=4))
    theta = plan.candidate_thetas[0]
    kernel = comparison.policy_paths(setup, theta, noise)
    loop = comparison.policy_paths(setup, theta, noise, sensed, seed=3)
    assert not np.array_equal(kernel, loop)
    with pytest.raises(ValueError, match='sensor_noise'):
        comparison.RunConditions(sensor_noise=(0.01, -1.0, 0.0, 0.0))


def test_the_reallocation_row_is_the_kernels_flight_of_the_law(tmp_path: Path) -> None:
    # Row (b) flies the law strategy:=reallocation flies: the demo's loop on the model, and
    # under the mock's conditions with the same truth, equals the compiled feedback kernel.
    from auv_fault_recovery.core.control import batched_feedback_rollout, ReallocationFeedback
    from auv_fault_recovery.core.model import ModelPerturbation
    record, _, _ = _synthetic_run(tmp_path)
    setup = comparison.analyse_plan(record, comparison=False).setup.with_changes(horizon=6.0)
    noise = command_noise(setup, 3, 0.02, 3)
    law = ReallocationFeedback(setup.vehicle, setup.faults, (*setup.target, 5.0), 5.0)
    kernel = batched_feedback_rollout(setup, law, noise, record=True).states[:, :, :2]
    loop = comparison.feedback_paths(setup, 5.0, noise, reallocate=True)
    assert np.max(np.abs(loop - kernel)) <= 1e-9
    conditions = comparison.RunConditions(damping_scale=0.8, thrust_scale=0.7,
                                          current_east=0.05)
    truth = ModelPerturbation(thrust_scale=np.full(3, 0.7), added_mass_scale=np.ones(3),
                              damping_scale=np.full(3, 0.8),
                              current_ned=np.tile([0.0, 0.05, 0.0], (3, 1)))
    kernel = batched_feedback_rollout(setup, law, noise, truth, record=True).states[:, :, :2]
    loop = comparison.feedback_paths(setup, 5.0, noise, reallocate=True, conditions=conditions)
    assert np.max(np.abs(loop - kernel)) <= 1e-9
    assert np.max(np.abs(loop - comparison.feedback_paths(setup, 5.0, noise, True))) > 1e-3


def _unisolated_record(final_x: float) -> dict:
    """Return a run whose fault was never isolated: the vehicle drives to x = final_x."""
    n = VEHICLE.thruster_count
    times = np.arange(0.0, 70.0, 0.5)
    odometry = [(t, min(0.2 * t, final_x), 0.0, 5.0, 0.0, 0.0) for t in times]
    return {'goal': [5.0, 0.0, 5.0], 'fault_injected_s': 4.5, 'odometry': odometry,
            'faults': [(0.0, 0.0, FaultState.healthy(n))], 'plans': [], 'statuses': [],
            'modes': [], 'failure': None, 'unisolated_end_s': 64.5}


def test_a_fault_that_is_never_isolated_is_flown_to_the_end() -> None:
    result = analysis.analyse_run(_unisolated_record(final_x=4.9))
    assert result['isolated'] is False and result['selected'] is None
    assert result['mission_end_s'] == 64.5
    assert result['final_error_m'] == pytest.approx(0.1)
    assert result['reached'] is True
    match = RESULT.match(summary.result_line(result))
    assert match and match.group(1) == 'true' and match.group(6) == 'false'
    missed = analysis.analyse_run(_unisolated_record(final_x=4.0))
    assert missed['reached'] is False and missed['final_error_m'] == pytest.approx(1.0)
    # Without the mission's end (a run cut short) there is no outcome to report.
    cut = _unisolated_record(final_x=4.9)
    del cut['unisolated_end_s']
    assert analysis.analyse_run(cut)['reached'] is False
    line, phase = mission.progress_text(20.0, 0.0, None, None, VEHICLE.thruster_names, 1.0,
                                        60.0, not_isolated=True)
    assert phase == 'not isolated' and 'not isolated' in line


def test_the_run_as_flown_is_measured_from_its_odometry() -> None:
    odometry = [(t, 0.1 * t, 0.0) for t in np.arange(0.0, 30.0, 0.5)]
    metrics = analysis.flown_metrics(odometry, start_s=10.0, end_s=25.0, final_error_m=0.05,
                                     target=(2.5, 0.0), tolerance=0.02, near=0.2, horizon=60.0)
    assert metrics['runs'] == 1 and metrics['final_error_p95_m'] is None
    # First sample within 0.2 m of x = 2.5: x = 2.3 at t = 23 s, 13 s after the start.
    assert metrics['time_to_near_mean_s'] == pytest.approx(13.0)
    assert metrics['share_within_near'] == 1.0 and metrics['share_within_tolerance'] == 0.0
    never = analysis.flown_metrics(odometry, 10.0, 12.0, 2.3, (2.5, 0.0), 0.02, 0.2, 60.0)
    assert never['time_to_near_mean_s'] == 60.0 and never['share_ever_near'] == 0.0
    with pytest.raises(ValueError):
        analysis.flown_metrics(odometry, 40.0, 50.0, 0.1, (2.5, 0.0), 0.02, 0.2, 60.0)


def test_conditions_are_the_mock_vehicles_parameters_and_fault() -> None:
    record = {'mock_parameters': {'damping_scale': 0.8, 'thrust_scale': 0.9,
                                  'current_north': 0.01, 'current_east': 0.05,
                                  'command_noise_std': 0.03},
              'fault_request': {'fault_thruster': 1, 'fault_type': 'partial',
                                'fault_value': 0.5}}
    conditions = comparison.RunConditions.from_record(record, VEHICLE.thruster_count)
    assert (conditions.damping_scale, conditions.thrust_scale) == (0.8, 0.9)
    assert np.array_equal(conditions.current_ned, [0.01, 0.05, 0.0])
    assert conditions.command_noise_std == 0.03
    assert conditions.faults.kind(1) == 'partial' and conditions.faults.efficiency[1] == 0.5
    nominal = comparison.RunConditions.from_record({}, VEHICLE.thruster_count)
    assert nominal.current_ned is None and nominal.faults is None
    with pytest.raises(ValueError):
        comparison.RunConditions(damping_scale=0.0)


def _double_fault(tmp_path: Path, names: list) -> dict:
    """Return the synthetic run's record with surge_port dead and sway partial 0.5 injected."""
    record, _, _ = _synthetic_run(tmp_path)
    n = VEHICLE.thruster_count
    both = FaultState.with_dead(n, [0]).with_fault(4, kind='partial', value=0.5)
    args = scenario.parse_args([a for name in names for a in ('--add-fault', name)],
                               VEHICLE.thruster_names, LIMITS)
    record['injected_faults'] = mission.injected_faults(args.faults, 0.0, VEHICLE.thruster_names)
    record['fault_request'] = mission.fault_request(args.faults, 0.0, VEHICLE.thruster_names)
    record['fault_injected_s'], record['fault_detected_s'] = 4.5, 4.7
    record['recovery_parameters']['deadline_s'] = 0.8       # what the summary prints
    # The monitor names surge_port first, then both; the plan answers the set.
    record['faults'] = [(0.0, 0.0, FaultState.healthy(n)),
                        (4.7, 1.0, FaultState.with_dead(n, [0])), (10.2, 1.5, both)]
    return record


def test_a_run_with_two_faults_names_both_and_flies_the_whole_set(tmp_path: Path,
                                                                  capsys) -> None:
    record = _double_fault(tmp_path, ['surge_port:dead', 'sway:partial:0.5@9'])
    record['statuses'].append((22.0, 3.0, {'state': 'done'}))
    result = analysis.analyse_run(record)
    assert result['faults'] == ['surge_port:dead@4.5', 'sway:partial:0.5@9']
    assert [(row['name'], row['isolated_s'], row['reported']) for row in result['isolations']] \
        == [('surge_port', 4.7, 'dead'), ('sway', 10.2, 'partial')]
    assert result['isolated'] is True and result['detect_s'] == pytest.approx(0.2)
    match = RESULT.match(summary.result_line(result))
    assert match and match.group(7) == 'surge_port:dead@4.5,sway:partial:0.5@9'
    assert match.group(8) == 'false' and match.group(9) == 'none'
    # The comparison's physics has the whole injected set.
    conditions = comparison.RunConditions.from_record(record, VEHICLE.thruster_count)
    assert conditions.faults == FaultState.with_dead(VEHICLE.thruster_count, [0]).with_fault(
        4, kind='partial', value=0.5)
    assert conditions.as_dict()['faults'] == ['dead', 'healthy', 'healthy', 'healthy',
                                              'partial']
    # The current the plan was computed in: the first planning status after the last change.
    assert analysis.planned_current(record) is None
    record['statuses'][:0] = [
        (4.8, 1.2, {'state': 'planning', 'current_estimate_ned': [0.0, 0.0, 0.0]}),
        (10.3, 1.6, {'state': 'planning', 'current_estimate_ned': [-0.02, 0.01, 0.0]}),
        (10.4, 1.7, {'state': 'planning', 'current_estimate_ned': [-0.03, 0.01, 0.0]})]
    assert analysis.planned_current(record) == [-0.02, 0.01, 0.0]
    args = scenario.parse_args([], VEHICLE.thruster_names)
    summary.print_summary(record, result, args, VEHICLE.thruster_names)
    out = capsys.readouterr().out
    assert '2 faults surge_port:dead@4.5, sway:partial:0.5@9' in out
    assert 'sway:partial:0.5@9 (sim 9.00 s, mission 9.00 s): isolated 1.200 s' in out
    assert 'named although' not in out
    # A fault never named, and a thruster named that did not fail, are both said.
    record['faults'][2] = (10.2, 1.5, FaultState.with_dead(VEHICLE.thruster_count, [0, 1]))
    result = analysis.analyse_run(record)
    assert result['isolated'] is False and result['detected'] is True
    summary.print_summary(record, result, args, VEHICLE.thruster_names)
    out = capsys.readouterr().out
    assert 'sway:partial:0.5@9 (sim 9.00 s, mission 9.00 s): NOT ISOLATED' in out
    assert 'named although no fault was injected on it: surge_starboard' in out
    assert analysis.wrongly_named(record, VEHICLE.thruster_names) == ['surge_starboard']


def _infeasible_record(tmp_path: Path) -> dict:
    """Return a run whose fault set (surge_port and sway dead) cannot be steered: surfacing."""
    record = _double_fault(tmp_path, ['surge_port:dead', 'sway:dead'])
    n = VEHICLE.thruster_count
    record['faults'][2] = (4.8, 1.1, FaultState.with_dead(n, [0, 4]))
    record['plans'] = []
    reason = ("infeasible: the usable thrusters ['surge_starboard'] span only 1 of the planar "
              'directions (surge, sway, yaw): lost directions surge, sway, yaw; the vehicle '
              'cannot be steered to a point in the plane; fallback (surface): surfacing at '
              '0.1 m/s')
    record['statuses'] = [(4.9, 1.2, {'state': 'failed', 'reason': reason})]
    # Up at 0.1 m/s from 5 m: the mission watched the fallback until the surface.
    record['odometry'] = [(t, 0.9, 0.0, max(0.05, 5.0 - 0.1 * max(0.0, t - 5.0)), 0.0, 0.0)
                          for t in np.arange(0.0, 55.0, 0.5)]
    record.update(infeasible_s=5.0, fallback_end_s=54.5, infeasible_reason=reason)
    return record


def test_an_infeasible_set_ends_with_the_fallback_and_says_so(tmp_path: Path,
                                                              capsys) -> None:
    record = _infeasible_record(tmp_path)
    result = analysis.analyse_run(record)
    assert result['infeasible'] is True and result['fallback'] == 'surface'
    assert result['reached'] is False and result['isolated'] is True
    assert result['mission_end_s'] == 54.5
    assert result['final_error_m'] == pytest.approx(2.0 - 0.9)     # goal (2, 0), at x 0.9
    assert result['depth_at_infeasible_m'] == pytest.approx(5.0) and \
        result['final_depth_m'] < 0.2
    line = summary.result_line(result)
    match = RESULT.match(line)
    assert match and match.group(1) == 'false' and match.group(5) == 'none'
    assert match.group(7) == 'surge_port:dead@4.5,sway:dead@4.5'
    assert (match.group(8), match.group(9)) == ('true', 'surface')
    args = scenario.parse_args([], VEHICLE.thruster_names)
    summary.print_summary(record, result, args, VEHICLE.thruster_names)
    out = capsys.readouterr().out
    assert 'recovery: INFEASIBLE at sim 5.00 s: infeasible: ' in out
    assert 'lost directions surge, sway, yaw' in out
    assert 'fallback flown: surface' in out and 'depth 5.00 m -> 0.0' in out
    # Surfacing from 5 m to 0.05 m is a depth error of 4.95 m (the rows have no angles).
    assert result['depth_error_m'] == pytest.approx(4.95) and match.group(11) == '4.950'
    assert 'max tilt nan deg (largest |roll| or |pitch|), max depth error 4.950 m from the ' \
        'start depth 5 m' in out
    assert 'NOT reached: the fault set is infeasible' in out
    assert mission.is_infeasible(record['statuses'][-1][2])
    assert not mission.is_infeasible({'state': 'failed', 'reason': 'planning error: x'})
    assert mission.fallback_watch_s({'infeasible_action': 'surface',
                                     'surface_rate_mps': 0.1}, 5.0) == \
        pytest.approx(50.0 + mission.FALLBACK_MARGIN_S)
    assert mission.fallback_watch_s({'infeasible_action': 'stop'}, 5.0) == \
        mission.FALLBACK_WATCH_S


def test_an_infeasible_run_exits_with_its_own_code(tmp_path: Path, monkeypatch,
                                                   capsys) -> None:
    # demo.main on a recorded run (no nodes): the RESULT line last, exit code 3, the report.
    record = _infeasible_record(tmp_path)
    monkeypatch.setattr(demo, 'ros_environment', lambda: contextlib.nullcontext(0))
    monkeypatch.setattr(demo.mission, 'run', lambda args, output, vehicle: dict(record))
    output = tmp_path / 'report'
    code = demo.main(['--add-fault', 'surge_port:dead', '--add-fault', 'sway:dead',
                      '--output', str(output), '--no-report'])
    lines = capsys.readouterr().out.strip().splitlines()
    assert code == scenario.EXIT_INFEASIBLE == 3, lines[-20:]
    assert RESULT.match(lines[-1]) and 'infeasible=true fallback=surface' in lines[-1]
    results = json.loads((output / 'results.json').read_text())
    assert results['result']['infeasible'] is True
    assert [f['name'] for f in results['scenario']['injected_faults']] == ['surge_port', 'sway']
    # The same run reached: 0; missed: 1.
    record.pop('infeasible_s')
    record['statuses'] = [(4.9, 1.2, {'state': 'done'})]
    assert demo.main(['--output', str(output), '--no-report']) == scenario.EXIT_MISSED


@pytest.mark.ros
def test_the_truth_vehicle_is_the_one_the_mock_vehicle_flies() -> None:
    from auv_fault_recovery.mock_vehicle_node import truth_model
    assert comparison.truth_vehicle(VEHICLE, 0.8, 0.7) == truth_model(VEHICLE, 0.8, 0.7)
    assert comparison.truth_vehicle(VEHICLE, 1.0, 1.0) is VEHICLE


def test_the_policy_loop_is_the_kernel_on_the_model(tmp_path: Path) -> None:
    record, _, _ = _synthetic_run(tmp_path)
    setup = comparison.analyse_plan(record, comparison=False).setup
    theta = comparison.plan_thetas(_synthetic_run(tmp_path)[0]['plans'][0][2], setup)[0]
    noise = command_noise(setup, 3, 0.02, 5)
    loop = comparison._policy_paths(setup, theta, noise, setup.vehicle, setup.faults, None)
    kernel = comparison.policy_paths(setup, theta, noise)
    assert np.max(np.abs(loop - kernel)) <= 1e-9
    # Under the mock's conditions (the kernel's path where it has a current, else the loop).
    conditions = comparison.RunConditions(damping_scale=0.8, thrust_scale=0.8,
                                          current_east=0.05)
    truth = comparison.truth_vehicle(setup.vehicle, 0.8, 0.8)
    loop = comparison._policy_paths(setup, theta, noise, truth, setup.faults,
                                    conditions.current_ned)
    flown = comparison.policy_paths(setup, theta, noise, conditions)
    assert np.max(np.abs(loop - flown)) <= 1e-9


def test_the_comparison_flies_the_mock_vehicles_conditions(tmp_path: Path) -> None:
    record, _, _ = _synthetic_run(tmp_path)
    setup = comparison.analyse_plan(record, comparison=False).setup
    theta = comparison.plan_thetas(record['plans'][0][2], setup)[0]
    noise = command_noise(setup, 2, 0.02, 5)
    still = comparison.policy_paths(setup, theta, noise)
    current = comparison.RunConditions(current_east=0.05)
    drifted = comparison.policy_paths(setup, theta, noise, current, jobs=1)
    # An open-loop policy does not correct the drift: about the current times the horizon.
    drift = drifted[:, -1, 1] - still[:, -1, 1]
    assert np.all(drift > 0.25 * 0.05 * setup.horizon)
    weaker = comparison.RunConditions(damping_scale=1.0, thrust_scale=0.5)
    slow = comparison.feedback_paths(setup, 5.0, noise, reallocate=True, conditions=weaker)
    fast = comparison.feedback_paths(setup, 5.0, noise, reallocate=True)
    travelled = np.linalg.norm(slow[:, -1] - slow[:, 0], axis=1)
    assert np.all(travelled < np.linalg.norm(fast[:, -1] - fast[:, 0], axis=1))


def test_the_comparison_adds_the_run_as_flown(tmp_path: Path) -> None:
    record, _, _ = _synthetic_run(tmp_path)
    record['statuses'].append((22.0, 3.0, {'state': 'done'}))
    result = analysis.analyse_run(record)
    report = comparison.analyse_plan(record, result, jobs=1)
    assert [row['key'] for row in report.rows] == ['a', 'b', 'c', 'd', 'e']
    flown = report.rows[4]
    assert flown['runs'] == 1 and flown['final_error_mean_m'] == result['final_error_m']
    assert report.paths['as_flown'].shape[0] == 1
    # Row (f) is left out by default (mpc_runs = 0), and the report says why.
    assert any(note.startswith('(f) NMPC') for note in report.notes)


def test_the_summary_says_which_strategy_flew() -> None:
    rows = [{'label': 'policy 1', 'kind': 'open_loop', 'score': 0.9, 'share_within_near': 0.1},
            {'label': 'reallocation', 'kind': 'reallocation', 'score': 0.0,
             'share_within_near': 1.0}]
    plan = {'portfolio': rows, 'portfolio_selected': 'reallocation', 'strategy_label':
            'reallocation', 'portfolio_alpha_sweep': [{'alpha': 0.0, 'selected': 'policy 1'},
                                                      {'alpha': 1.0,
                                                       'selected': 'reallocation'}]}
    text = summary.portfolio_text(plan, 0.2)
    assert text.startswith('flown: reallocation (reallocation)')
    assert 'among 2 strategies' in text and '100% of its runs within 0.2 m' in text
    assert '0: policy 1, 1: reallocation' in text
    # A plan of the paper's strategies has no portfolio: the policy it flies is named.
    assert summary.portfolio_text({'strategy_label': 'policy 2', 'strategy': 'open_loop'},
                                  0.2) == 'flown: policy 2 (open_loop; no portfolio scored)'


def test_the_vehicle_option_reaches_the_nodes_and_names_the_thrusters(tmp_path) -> None:
    # --vehicle FILE: the thrusters are that vehicle's (by name or index), and every node gets
    # the file as vehicle_config; a file that does not load is a usage error.
    from repo_paths import REPO_ROOT
    path = REPO_ROOT / 'config' / 'bluerov2_heavy.yaml'
    heavy = demo.chosen_vehicle(['--vehicle', str(path), '--thruster', 'h_front_port'])
    assert heavy.name == 'bluerov2_heavy'
    args = scenario.parse_args(['--vehicle', str(path), '--thruster', 'h_front_port'],
                               heavy.thruster_names, (heavy.command_min, heavy.command_max))
    assert args.thruster_index == heavy.thruster_names.index('h_front_port')
    arguments = scenario.node_arguments(args)
    assert {arguments[name]['vehicle_config'] for name in arguments} == {str(path.resolve())}
    assert demo.chosen_vehicle([]).name == 'girona500'
    broken = tmp_path / 'broken.yaml'
    broken.write_text('name: nothing\n')
    with pytest.raises(SystemExit) as stop:
        demo.chosen_vehicle(['--vehicle', str(broken)])
    assert stop.value.code == 2
