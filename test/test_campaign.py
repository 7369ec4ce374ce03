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

"""Campaign grid, table, report, plan library file and runner (in-process Dask, stand-in)."""

import csv
import io
import json
import math
from pathlib import Path
import shlex

from auv_fault_recovery.campaign.grid import bundled_config_path, campaign_config_from_dict, \
    expand, load_campaign_config
from auv_fault_recovery.campaign.progress import Progress
from auv_fault_recovery.campaign.report import replay_command, worst_class_margin, worst_rows, \
    write_report
from auv_fault_recovery.campaign.results import comparable_rows, read_rows, ResultsTable, \
    TABLE_NAME
from auv_fault_recovery.campaign.runner import CampaignOutcome, check_scenarios, \
    flight_methods, run_campaign, run_task
from auv_fault_recovery.campaign.standin import METHODS
from auv_fault_recovery.core.model import FaultState, load_default_vehicle
from auv_fault_recovery.core.planning import plan_library_file as plf
from auv_fault_recovery.core.planning import PlanLibrary
from auv_fault_recovery.core.sim import initial_state, RolloutSetup
from auv_fault_recovery.demo import build_parser
import numpy as np
import pytest

NAMES = ('surge_port', 'surge_starboard', 'heave_bow', 'heave_stern', 'sway')
STANDIN = 'auv_fault_recovery.campaign.standin:fly_method'


def small_campaign(**changes) -> dict:
    """Return a small stand-in campaign as YAML data: 2 x 2 x 1 x 1 x 2 x 1 x 2 seeds x 5."""
    data = {'flight': STANDIN,
            'faults': [{'type': 'dead'}, {'type': 'partial', 'value': 0.5}],
            'thrusters': ['surge_port', 4], 'starts': ['rest'], 'goals': [[3.0, 0.0]],
            'conditions': {'nominal': {}, 'mismatch': {
                'damping_scale': 0.8, 'thrust_scale': 0.8, 'current_ned': [0.0, 0.05, 0.0]}},
            'seeds': 2}
    data.update(changes)
    return data


def specs_of(data: dict) -> list:
    config = campaign_config_from_dict(data, NAMES)
    return expand(config, flight_methods(config.flight, config.methods), NAMES)


def test_default_campaign_is_the_issue_matrix() -> None:
    campaign = load_campaign_config(bundled_config_path(), NAMES)
    # Each bundled vehicle (issue #29): the Girona 500 first, as before, then the BlueROV2.
    assert campaign.vehicle_names == ('girona500', 'bluerov2_heavy')
    config, heavy = campaign.parts
    assert [f.label for f in config.faults[:4]] == ['dead', 'partial 0.5', 'stuck 0.3',
                                                    'inverted']
    # Then issue #30's double faults, each skipped on the thruster its further fault names.
    assert [f.family for f in config.faults[4:]] == ['double dead+partial', 'double dead+dead',
                                                     'later partial+partial', 'later dead+dead']
    assert config.thrusters == (0, 1, 4)
    assert set(config.starts) == {'cruising', 'rest'}
    assert config.goals == ((3.0, 0.0), (0.0, 3.0), (-2.0, 4.0))
    mismatch = [c for c in config.conditions if c.name != 'nominal'][0]
    assert (mismatch.damping_scale, mismatch.thrust_scale) == (0.8, 0.8)
    assert mismatch.current_ned == (0.0, 0.05, 0.0)
    specs = expand(config, METHODS, NAMES)
    combinations = 4 * 3 + 2 + 3 + 2 + 2       # single faults x thrusters; double faults
    assert len(specs) == combinations * 2 * 3 * 2 * len(config.seeds) * len(METHODS)
    # The BlueROV2 Heavy: a front, a rear and a vertical thruster, its own double faults (none
    # on a thruster of the grid, so none skipped).
    assert [heavy.vehicle_thrusters[t] for t in heavy.thrusters] == \
        ['h_front_starboard', 'h_rear_starboard', 'v_front_starboard']
    assert [f.label for f in heavy.faults[:4]] == [f.label for f in config.faults[:4]]
    both = expand(campaign, METHODS, NAMES)
    assert len(both) == len(specs) + (4 + 4) * 3 * 2 * 3 * 2 * len(heavy.seeds) * len(METHODS)
    assert len({s.scenario_id for s in both}) == len(both)


def test_grid_order_puts_the_methods_of_a_scenario_together() -> None:
    specs = specs_of(small_campaign())
    assert [s.method for s in specs[:5]] == list(METHODS)
    assert len({(s.scenario_kwargs()['seed'], s.fault.kind) for s in specs[:5]}) == 1
    assert [s.scenario_id for s in specs] == [s.scenario_id for s in specs_of(small_campaign())]


def test_scenario_id_changes_with_what_defines_the_scenario() -> None:
    plain = specs_of(small_campaign())
    longer = specs_of(small_campaign(scenario={'duration_s': 30.0}))
    tuned = specs_of(small_campaign(variants={'default': {'alpha': 0.25}}))
    assert not {s.scenario_id for s in plain} & {s.scenario_id for s in longer}
    assert not {s.scenario_id for s in plain} & {s.scenario_id for s in tuned}
    assert longer[0].scenario_kwargs()['duration_s'] == 30.0
    assert tuned[0].to_task()['overrides'] == {'alpha': 0.25}


@pytest.mark.parametrize('change, message', [
    ({'faults': [{'type': 'melted'}]}, 'fault type'),
    ({'thrusters': ['rudder']}, 'thruster'),
    ({'starts': ['hovering']}, 'start'),
    ({'goals': [[1.0]]}, 'goal'),
    ({'seeds': 0}, 'seeds'),
    ({'colour': 'red'}, 'unknown keys'),
    ({'conditions': {'hot': {'temperature': 30}}}, 'condition hot'),
    ({'flight': 'no_colon'}, 'module:function'),
])
def test_bad_campaigns_are_rejected_with_the_reason(change, message) -> None:
    with pytest.raises(ValueError, match=message):
        campaign_config_from_dict(small_campaign(**change), NAMES)


def test_a_fault_with_further_faults_expands_into_classes_of_its_own() -> None:
    # A double fault in the same step and a later second failure; crossed with the thruster
    # the further fault names, the scenario is skipped (one thruster cannot fail twice).
    faults = [{'type': 'dead', 'also': [{'thruster': 'sway', 'type': 'partial', 'value': 0.5}]},
              {'type': 'dead', 'also': [{'thruster': 1, 'type': 'dead', 'delay_s': 20.0}]}]
    specs = specs_of(small_campaign(faults=faults, conditions={'nominal': {}}, seeds=1))
    together = [s for s in specs if s.fault.also[0][1] == 'sway']
    later = [s for s in specs if s.fault.also[0][1] == 'surge_starboard']
    assert {s.thruster_name for s in together} == {'surge_port'}        # sway + sway skipped
    assert {s.thruster_name for s in later} == {'surge_port', 'sway'}
    assert together[0].scenario_class == 'double dead+partial / rest / nominal'
    assert later[0].scenario_class == 'later dead+dead / rest / nominal'
    assert together[0].scenario_kwargs()['more_faults'] == ((4, 'partial', 0.5, 0.0),)
    assert later[0].table_fields()['faults'] == 'surge_port dead + surge_starboard dead @ 20 s'
    assert '+sway.partial-' in together[0].scenario_id
    # A single fault's scenario has no more_faults: its id is what it was.
    single = specs_of(small_campaign(conditions={'nominal': {}}, seeds=1))[0]
    assert 'more_faults' not in single.scenario_kwargs()


@pytest.mark.parametrize('also, message', [
    ([{'type': 'dead'}], 'further fault'),
    ([{'thruster': 'rudder', 'type': 'dead'}], 'thruster'),
    ([{'thruster': 'sway', 'type': 'dead', 'delay_s': -1.0}], 'delay_s'),
    ([{'thruster': 'sway', 'type': 'melted'}], 'fault type'),
])
def test_bad_further_faults_are_rejected(also, message) -> None:
    with pytest.raises(ValueError, match=message):
        campaign_config_from_dict(small_campaign(faults=[{'type': 'dead', 'also': also}]),
                                  NAMES)


def test_unknown_method_of_the_flight_is_rejected() -> None:
    with pytest.raises(ValueError, match='no method'):
        specs_of(small_campaign(methods=['recovery', 'mpc']))


def test_a_bad_campaign_file_names_itself(tmp_path) -> None:
    path = tmp_path / 'broken.yaml'
    path.write_text('faults: [\n')
    with pytest.raises(ValueError, match='broken.yaml'):
        load_campaign_config(path, NAMES)


def test_a_string_field_of_the_flight_is_passed_and_checked_before_flying() -> None:
    flight = 'auv_fault_recovery.core.recovery.closed_loop:fly_method'
    monitored = specs_of(small_campaign(flight=flight, methods=['reallocation'],
                                        scenario={'detection': 'monitor'}))
    assert {s.scenario_kwargs()['detection'] for s in monitored} == {'monitor'}
    check_scenarios(monitored, flight)
    misspelt = specs_of(small_campaign(flight=flight, methods=['reallocation'],
                                       scenario={'detection': 'monitr'}))
    with pytest.raises(ValueError, match=f'scenario {misspelt[0].scenario_id}: detection'):
        check_scenarios(misspelt, flight)
    with pytest.raises(ValueError, match='scenario: duration_s must be a number'):
        specs_of(small_campaign(scenario={'duration_s': [60.0]}))


def test_task_that_raises_becomes_an_error_row() -> None:
    spec = specs_of(small_campaign(variants={'v': {'standin_fail_method': 'top1'}}))[2]
    assert spec.method == 'top1'
    outcome = run_task(spec.to_task(), STANDIN)
    assert 'RuntimeError' in outcome['exception']
    assert outcome['result']['reached'] is False
    missing = run_task(spec.to_task(), 'auv_fault_recovery.no_such_module:fly')
    assert 'cannot import' in missing['exception']


def test_stand_in_is_deterministic_in_its_seed() -> None:
    specs = specs_of(small_campaign())
    first = [run_task(s.to_task(), STANDIN)['result'] for s in specs[:10]]
    again = [run_task(s.to_task(), STANDIN)['result'] for s in specs[:10]]
    timings = ('compute_s', 'cpu_s')
    strip = [{k: v for k, v in r.items() if k not in timings} for r in first]
    assert strip == [{k: v for k, v in r.items() if k not in timings} for r in again]
    seeds = {s.scenario_kwargs()['seed']: r['final_error_m'] for s, r in zip(specs[:10], first)
             if s.method == 'none'}
    assert len(set(seeds.values())) == len(seeds) == 2


def test_table_repairs_a_torn_row_and_the_last_row_counts(tmp_path) -> None:
    path = tmp_path / TABLE_NAME
    with ResultsTable(path) as table:
        columns = table._writer.fieldnames
        for k, error in enumerate(('', 'boom', '')):
            row = dict.fromkeys(columns, '')
            row.update(scenario_id=f'id{k % 2}', exception=error, compute_s=str(k))
            table.append(row)
    with path.open('a') as stream:
        stream.write('"id9",half a ro')              # a crash mid-row
    with ResultsTable(path):
        pass
    rows = read_rows(path)
    assert [r['scenario_id'] for r in rows] == ['id1', 'id0']
    assert rows[1]['compute_s'] == '2'                  # the later id0 row
    assert path.read_text().endswith('\n')
    assert 'id9' not in path.read_text()
    assert all('compute_s' not in r for r in comparable_rows(rows))


def test_table_of_another_layout_is_refused(tmp_path) -> None:
    (tmp_path / TABLE_NAME).write_text('a,b\n1,2\n')
    with pytest.raises(ValueError, match='another output folder'):
        ResultsTable(tmp_path / TABLE_NAME)


def test_replay_command_is_accepted_by_the_demo() -> None:
    specs = specs_of(small_campaign(variants={'v': {'alpha': 0.25}}))
    spec = [s for s in specs if s.condition.name == 'mismatch' and s.fault.kind == 'partial'][0]
    row = {k: (str(v) if not isinstance(v, str) else v) for k, v in spec.table_fields().items()}
    command = replay_command(row)
    assert command.startswith('make demo ARGS=')
    args = build_parser().parse_args(shlex.split(shlex.split(command)[2][len('ARGS='):]))
    assert (args.fault, args.fault_value, args.goal, args.seed) == \
        ('partial', 0.5, [3.0, 0.0], spec.seed)
    assert int(args.thruster) == spec.thruster
    assert sorted(args.mock_param) == ['current_east=0.05', 'damping_scale=0.8',
                                       'thrust_scale=0.8']
    assert args.recovery_param == ['alpha=0.25']


def rows_for_margin(cells: dict) -> list:
    rows = []
    for (scenario_class, method), outcomes in cells.items():
        for reached in outcomes:
            rows.append({'scenario_class': scenario_class, 'method': method, 'exception': '',
                         'feasible': 'true', 'reached': 'true' if reached else 'false'})
    return rows


def test_worst_class_margin_is_the_minimum_over_classes() -> None:
    rows = rows_for_margin({
        ('a', 'recovery'): [1, 1], ('a', 'paper'): [1, 0], ('a', 'top1'): [0, 0],
        ('b', 'recovery'): [1, 0], ('b', 'reallocation'): [1, 1], ('b', 'none'): [1, 1]})
    assert worst_class_margin(rows) == pytest.approx(-0.5)
    rows.append({'scenario_class': 'b', 'method': 'recovery', 'exception': '',
                 'feasible': 'false', 'reached': 'false'})     # infeasible: not counted
    assert worst_class_margin(rows) == pytest.approx(-0.5)


def test_progress_prints_plain_lines_off_a_terminal() -> None:
    stream = io.StringIO()
    now = [0.0]
    progress = Progress(4, resumed=1, resumed_successes=1, stream=stream, clock=lambda: now[0])
    for k in range(3):
        now[0] += 10.0
        progress.update(success=k == 0, error=k == 2)
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith('[') and '2/4' in lines[0]
    assert '4/4' in lines[-1] and 'success 2 (50%)' in lines[-1] and 'errors 1' in lines[-1]
    assert '\r' not in stream.getvalue()


def plan_setup(goal=(3.0, 0.0)) -> RolloutSetup:
    vehicle = load_default_vehicle()
    return RolloutSetup(vehicle, FaultState.with_dead(5, [0]),
                        tuple(initial_state(vehicle, position=(0.0, 0.0, 5.0))), goal)


def test_plan_library_file_round_trip_and_node_lookup(tmp_path) -> None:
    setup = plan_setup()
    theta = np.linspace(-0.5, 0.5, setup.parameter_count)
    record = plf.PlanRecord.from_setup(setup, theta, predicted_final_error_m=0.05, source='x')
    other = plf.PlanRecord.from_setup(plan_setup((0.0, 3.0)), -theta)
    path = plf.save_plan_library(tmp_path / 'plans.json', [record, other], vehicle='girona500')
    loaded = plf.load_plan_library(path, vehicle='girona500')
    assert loaded == [record, other]
    assert math.isnan(loaded[1].predicted_final_error_m)
    library = PlanLibrary(capacity=10)
    assert plf.install_records(library, loaded, thruster_count=5) == 2
    found = library.lookup(plan_setup((3.2, 0.1)))
    np.testing.assert_allclose(found[0], theta)
    assert len(found) == 1                              # (0, 3) is too far from (3.2, 0.1)
    assert len(library.lookup(RolloutSetup(setup.vehicle, FaultState.with_dead(5, [1]),
                                           setup.start, setup.target))) == 0


def test_plan_library_file_errors_name_the_problem(tmp_path) -> None:
    record = plf.PlanRecord.from_setup(plan_setup(), np.zeros(plan_setup().parameter_count))
    path = plf.save_plan_library(tmp_path / 'plans.json', [record], vehicle='girona500')
    with pytest.raises(ValueError, match='not .girona600'):
        plf.load_plan_library(path, vehicle='girona600')
    document = json.loads(path.read_text())
    document['plans'][0]['theta'] = [0.0, 1.0]
    path.write_text(json.dumps(document))
    with pytest.raises(ValueError, match='plan 0: plan: theta must have'):
        plf.load_plan_library(path)
    document['version'] = 99
    path.write_text(json.dumps(document))
    with pytest.raises(ValueError, match='version 99'):
        plf.load_plan_library(path)
    (tmp_path / 'bad.json').write_text('{')
    with pytest.raises(ValueError, match='not valid JSON'):
        plf.load_plan_library(tmp_path / 'bad.json')


def test_best_records_keeps_the_best_of_near_duplicates() -> None:
    setup = plan_setup()
    zeros = np.zeros(setup.parameter_count)
    worse = plf.PlanRecord.from_setup(setup, zeros, predicted_final_error_m=0.3)
    better = plf.PlanRecord.from_setup(plan_setup((3.01, 0.0)), zeros + 0.1,
                                       predicted_final_error_m=0.1)
    far = plf.PlanRecord.from_setup(plan_setup((0.0, 3.0)), zeros, predicted_final_error_m=0.5)
    assert plf.best_records([worse, far, better]) == [better, far]


@pytest.fixture(scope='module')
def threaded_client():
    """Yield a client of an in-process Dask cluster of two threads (the stand-in is cheap)."""
    from distributed import Client, LocalCluster
    # tcp on 127.0.0.1, so that the scheduler's HTTP endpoints listen on loopback too.
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, protocol='tcp://',
                      host='127.0.0.1', dashboard_address=None,
                      scheduler_kwargs={'dashboard_address': '127.0.0.1:0'}) as cluster, \
            Client(cluster) as client:
        yield client


def test_campaign_resumes_and_records_errors(tmp_path, threaded_client) -> None:
    variants = {'v': {'standin_fail_method': 'paper', 'standin_infeasible_thruster': 4}}
    specs = specs_of(small_campaign(variants=variants))
    stream = io.StringIO()
    first = run_campaign(specs[:7], STANDIN, tmp_path, threaded_client, stream=stream)
    assert first.ran == 7 and len(first.rows) == 7
    seen = []
    second = run_campaign(specs, STANDIN, tmp_path, threaded_client, stream=stream,
                          on_row=seen.append)
    assert second.ran == len(specs) - 7 == len(seen)
    assert [r['scenario_id'] for r in second.rows] == [s.scenario_id for s in specs]
    with (tmp_path / TABLE_NAME).open(newline='') as table:
        ids = [row['scenario_id'] for row in csv.DictReader(table)]
    assert sorted(ids) == sorted(s.scenario_id for s in specs)      # each exactly once
    errors = [r for r in second.rows if r['exception']]
    assert {r['method'] for r in errors} == {'paper'}
    assert len(errors) == sum(1 for s in specs if s.method == 'paper')
    infeasible = [r for r in second.rows if not r['exception'] and r['feasible'] == 'false']
    assert infeasible and all(r['thruster'] == '4' for r in infeasible)
    assert second.failed == len(errors) and second.infeasible == len(infeasible)
    line = second.summary_line()
    assert line.startswith(f'CAMPAIGN scenarios={len(specs)} failed={len(errors)} success=')
    third = run_campaign(specs, STANDIN, tmp_path, threaded_client, stream=stream,
                         retry_errors=True)
    assert third.ran == len(errors)
    assert comparable_rows(third.rows) == comparable_rows(second.rows)


def test_campaign_writes_report_and_plans(tmp_path, threaded_client) -> None:
    specs = specs_of(small_campaign())
    outcome = run_campaign(specs, STANDIN, tmp_path, threaded_client, record_plans=True,
                           stream=io.StringIO())
    report = write_report(outcome.rows, tmp_path, wall_s=outcome.wall_s)
    for name in ('success_heatmap.png', 'final_error.png', 'compute_time.png', 'summary.json'):
        assert (tmp_path / name).stat().st_size > 0
    text = report.read_text()
    assert 'make demo ARGS=' in text and '| recovery |' in text
    # What the flight says it was told of the fault goes in the worst scenarios' rows.
    rows = [dict(row) for row in outcome.rows]
    worst = worst_rows(rows, 'recovery', count=1)[0]
    worst['extra'] = json.dumps({'first_isolation': 'sway partial (efficiency 0.47)',
                                 'detection_s': 7.55})
    text = write_report(rows, tmp_path / 'told').read_text()
    assert f'| {worst["scenario_id"]} |' in text
    assert '| sway partial (efficiency 0.47), 7.55 s |' in text
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['scenarios'] == len(specs)
    assert summary['methods']['recovery']['count'] == len(specs) // len(METHODS)
    from auv_fault_recovery.campaign.runner import read_plans
    plans = read_plans(tmp_path)
    assert plans and {sid for sid, _ in plans} <= {s.scenario_id for s in specs}
    records = [plf.PlanRecord.from_dict(plan) for _, plan in plans]
    assert all(len(r.theta) == 16 for r in records)
    methods = {sid.rsplit('-', 2)[1] for sid, _ in plans}
    assert methods == {'paper', 'recovery'}         # records and (setup, theta, error) tuples


def test_outcome_counts_exclude_infeasible_and_errors() -> None:
    def row(reached, feasible='true', exception=''):
        return {'reached': reached, 'feasible': feasible, 'exception': exception, 'error': ''}
    outcome = CampaignOutcome(rows=(row('true'), row('false'), row('false', 'false'),
                                    row('false', '', 'boom')), ran=4, wall_s=1.0)
    assert (outcome.failed, outcome.infeasible, len(outcome.flown)) == (1, 1, 2)
    assert outcome.success == 0.5
    assert Path(TABLE_NAME).suffix == '.csv'


def test_a_campaign_names_its_vehicle_and_its_thrusters(tmp_path) -> None:
    # `vehicle:` a file (here the bundled BlueROV2 Heavy, found in config/): the thrusters are
    # its names, the ids and the tasks carry it, and the bundled vehicle's ids do not change.
    data = small_campaign(vehicle='bluerov2_heavy.yaml', thrusters=['h_front_port', 5],
                          conditions={'nominal': {}}, seeds=1)
    config = campaign_config_from_dict(data, NAMES)
    assert config.vehicle_name == 'bluerov2_heavy'
    specs = expand(config, ('recovery',), NAMES)
    assert {s.thruster_name for s in specs} == {'h_front_port', 'v_front_port'}   # ArduSub order
    assert all(s.scenario_id.startswith('bluerov2_heavy-') for s in specs)
    task = specs[0].to_task()
    assert task['vehicle'] == config.vehicle_file and Path(task['vehicle']).is_file()
    assert specs[0].table_fields()['vehicle'] == 'bluerov2_heavy'
    plain = specs_of(small_campaign(conditions={'nominal': {}}, seeds=1))
    assert 'vehicle' not in plain[0].to_task() and '-bluerov2' not in plain[0].scenario_id
    with pytest.raises(ValueError, match='thruster'):
        campaign_config_from_dict(small_campaign(vehicle='bluerov2_heavy.yaml'), NAMES)
    with pytest.raises(ValueError):
        campaign_config_from_dict(small_campaign(vehicle='no_such_vehicle.yaml'), NAMES)


def test_a_task_flies_the_vehicle_it_names() -> None:
    # The runner loads the task's vehicle file and hands it to the flight.
    from auv_fault_recovery.campaign.runner import run_task
    data = {'flight': 'auv_fault_recovery.core.recovery.closed_loop:fly_method',
            'vehicle': 'bluerov2_heavy.yaml', 'faults': [{'type': 'dead'}],
            'thrusters': ['h_front_port'], 'goals': [[0.5, 0.0]], 'methods': ['none'],
            'scenario': {'duration_s': 2.0}}
    config = campaign_config_from_dict(data, NAMES)
    [spec] = expand(config, ('none',), NAMES)
    outcome = run_task(spec.to_task(), config.flight)
    assert outcome['exception'] == ''
    assert math.isfinite(float(outcome['result']['max_tilt_deg']))
