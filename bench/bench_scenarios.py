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
Benchmark of issue #10 item 6: the scenario matrix, every method, on the campaign runner.

One code path with `recovery_campaign` (#14 item 3): the matrix is a campaign YAML
(config/campaign_reduced.yaml by default, 32 scenarios; --full: config/campaign_default.yaml,
issue #10's whole matrix, 144 scenarios x 3 seeds), each scenario and method one Dask task on
an embedded LocalCluster of --workers processes (2: this machine's cores), flown by the flight
function of the YAML (core/recovery/closed_loop.py: the node's executive on the core model). The
table (results.csv), the heat-map (success_heatmap.png, scenario class x method) and the report go
to --output; the run starts afresh unless --resume.

BENCH lines, over the scenarios the flight marks feasible (the infeasible are counted apart,
`scenarios_infeasible`; scenarios that raised are counted in `scenarios_raised`):
  scenarios_success_<method>: share of runs ending within 0.2 m of the goal at the mission
    end T (scenarios_success_none, scenarios_success_reallocation, scenarios_success_top1,
    scenarios_success_paper, scenarios_success_paper_refined, scenarios_success_recovery,
    scenarios_success_mpc);
  scenarios_success_held_<method>, beside each: the stricter criterion (FlightResult.held,
    core/recovery/closed_loop.py): within 0.2 m at T and, where the true fault set can hold
    a position, within 0.2 m over the last 5 s and below 0.05 m/s at T; the flights that
    cannot hold (stuck sway) are scored by the arrival (the per-class table says how many);
  scenarios_upright_<method>: share of its flights whose largest |roll| or |pitch| from the
    fault on stayed within 45 deg (report.UPRIGHT_TILT_DEG; the two criteria above score the
    plane only);
  scenarios_cpu_s_p50_<method>: the whole flight's CPU of the method (every plan, solve and
    control command; the truth's simulation excluded), median over its flights;
  scenarios_final_error_p95_m_<method> (scenarios_final_error_p95_m_recovery,
    scenarios_final_error_p95_m_mpc, ...);
  scenarios_success_<method>_<vehicle>, scenarios_success_held_<method>_<vehicle>,
    scenarios_final_error_p95_m_<method>_<vehicle> (e.g. scenarios_success_recovery_girona500,
    scenarios_success_recovery_bluerov2_heavy, scenarios_final_error_p95_m_recovery_girona500,
    scenarios_final_error_p95_m_recovery_bluerov2_heavy): every method's figures over one vehicle's
    flights (the campaign's `vehicle` or `vehicles`; the Girona 500, girona500, by default),
    with scenarios_worst_class_margin_<vehicle>, _held_<vehicle>, and
    scenarios_max_tilt_deg_p95_<vehicle>, scenarios_depth_error_m_p95_<vehicle>;
  scenarios_max_tilt_deg_p95, scenarios_depth_error_m_p95: over the recovery's flights of every
    vehicle, from the fault on, the largest |roll| or |pitch| and distance from the start
    depth (issue #29: the planar error alone cannot tell a flight that flipped);
  scenarios_worst_class_margin: min over classes (fault type x start x condition) of
    success(recovery) - max(success of reallocation, top1, paper, paper_refined);
    scenarios_worst_class_margin_held the same on the held criterion;
    scenarios_worst_class_margin_vs_mpc and _vs_mpc_held against the NMPC alone;
  scenarios_count: feasible scenarios (grid points x seeds) run;
  first_plan_success_usable_faults (when the flight reports first_plan_error_m): share of
    the recovery's runs with a usable faulty thruster (partial, inverted) whose first plan was
    predicted to end within 0.2 m (noiseless planning model, before any replan);
  plan_noiseless_final_error_m_p50_scenarios, _p95_scenarios: the selected policy's
    predicted (noiseless planning model) final error, over the 'paper_refined' method's flights
    (the covariance selection of the refined candidates, first plan, no replan; the search
    bounded by the flight's generations, not by the node's deadline: what the 'paper' flights
    measured before issue #28); plan_noiseless_final_error_m_p50_scenarios_paper and _p95_
    the same over the 'paper' flights (DE alone);
  scenarios_wall_s: the campaign's wall time;
  with --detection monitor (the fault monitor's detector in the loop instead of the fixed
    detection latency, core/recovery/closed_loop.py): scenarios_detection_s_p50 and _p95 (fault to
    the first fault set the recovery was told, over the recovery's flights), and
    scenarios_first_isolation_other_kind (share of them first told another fault kind than
    the true one, e.g. a stuck rotor first isolated as partial).
Before them: the per-method table, the per-class table on both criteria and each method's
budget (what bounds its computation in the flights: DE generations per plan and no wall
deadline, the NMPC's iteration caps).
Targets (#10): success_recovery >= 0.95 and above every single method, worst_class_margin >= 0,
final_error_p95_m_recovery <= 0.15 m; (#28) the same on the held criterion.
"""

import argparse
from dataclasses import replace
import math
import os
from pathlib import Path

from auv_fault_recovery.campaign import runner
from auv_fault_recovery.campaign.grid import bundled_config_path, expand, load_campaign_config
from auv_fault_recovery.campaign.report import class_lines, flown, method_summary, \
    methods_of, REACH_RADIUS_M, worst_class_margin, write_report
from auv_fault_recovery.campaign.results import extra_fields, TABLE_NAME
from auv_fault_recovery.core.model import load_default_vehicle
from auv_fault_recovery.core.recovery import DETECTIONS
import numpy as np

USABLE_FAULTS = ('partial', 'inverted')     # the faulty thruster still obeys, scaled or negated


def scenario_key(row: dict) -> tuple:
    """Return a row's matrix scenario (everything but the method)."""
    return tuple(row.get(k, '') for k in ('fault_type', 'fault_value', 'thruster', 'faults',
                                          'start', 'goal_x', 'goal_y', 'condition', 'variant',
                                          'seed'))


def first_plan_errors(rows, keep) -> list:
    """Return the first plan's predicted final error, m, of the flown rows that keep(row)."""
    errors = [extra_fields(row).get('first_plan_error_m') for row in flown(rows) if keep(row)]
    return [float(e) for e in errors if e is not None and math.isfinite(float(e))]


def first_plan_success(rows) -> float:
    """Return the share of usable-fault recovery runs whose first plan was predicted on goal."""
    errors = first_plan_errors(rows, lambda row: row['method'] == 'recovery' and
                               row['fault_type'] in USABLE_FAULTS)
    return sum(e <= REACH_RADIUS_M for e in errors) / len(errors) if errors else math.nan


def selected_policy_errors(rows, method: str = 'paper_refined') -> list:
    """Return the first plan's predicted final error of every flight of `method`, m."""
    return first_plan_errors(rows, lambda row: row['method'] == method)


def detection_figures(rows) -> tuple:
    """Return (detection times s, share first isolated as another kind) of recovery flights."""
    told = [row for row in flown(rows) if row['method'] == 'recovery']
    times = [float(extra_fields(row).get('detection_s', math.nan)) for row in told]
    other = [extra_fields(row).get('first_isolation_kind') != row['fault_type'] for row in told]
    share = sum(other) / len(other) if other else math.nan
    return [t for t in times if math.isfinite(t)], share


def vehicle_lines(rows: list, vehicle: str) -> None:
    """Print one vehicle's figures: every method's, named by the vehicle (issue #29)."""
    summary = method_summary(rows)
    for method, figures in summary.items():
        print(f'BENCH scenarios_success_{method}_{vehicle} {figures["success"]:.3f}')
        print(f'BENCH scenarios_success_held_{method}_{vehicle} {figures["success_held"]:.3f}')
        print(f'BENCH scenarios_final_error_p95_m_{method}_{vehicle} '
              f'{figures["final_error_p95_m"]:.3f}')
        print(f'BENCH scenarios_upright_{method}_{vehicle} {figures["upright"]:.3f}')
    if 'recovery' in summary:
        print(f'BENCH scenarios_max_tilt_deg_p95_{vehicle} '
              f'{summary["recovery"]["max_tilt_deg_p95"]:.2f}')
        print(f'BENCH scenarios_depth_error_m_p95_{vehicle} '
              f'{summary["recovery"]["depth_error_m_p95"]:.3f}')
    print(f'BENCH scenarios_worst_class_margin_{vehicle} {worst_class_margin(rows):.3f}')
    print(f'BENCH scenarios_worst_class_margin_held_{vehicle} '
          f'{worst_class_margin(rows, criterion="held"):.3f}')


def main() -> None:
    """Run the matrix and print the BENCH lines."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--full', action='store_true',
                        help="issue #10's whole matrix (config/campaign_default.yaml)")
    parser.add_argument('--config', type=Path, default=None, help='another campaign YAML')
    parser.add_argument('--workers', type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument('--limit', type=int, default=None, help='only the first N tasks')
    parser.add_argument('--output', type=Path, default=None,
                        help='default results/bench_scenarios[-full]')
    parser.add_argument('--resume', action='store_true', help='keep the rows already there')
    parser.add_argument('--detection', choices=DETECTIONS, default=None,
                        help='how the recovery learns of the fault (FlightScenario.detection); '
                        'default: the campaign YAML setting (latency)')
    options = parser.parse_args()
    path = options.config or bundled_config_path(
        'campaign_default.yaml' if options.full else 'campaign_reduced.yaml')
    output = options.output or Path('results') / (
        ('bench_scenarios-full' if options.full else 'bench_scenarios') +
        ('-monitor' if options.detection == 'monitor' else ''))
    names = load_default_vehicle().thruster_names
    config = load_campaign_config(path, names)
    if options.detection is not None:
        common = {**dict(config.common), 'detection': options.detection}
        config = replace(config, common=tuple(sorted(common.items())))
    methods = runner.flight_methods(config.flight, config.methods)
    specs = expand(config, methods, names)[:options.limit]
    runner.check_scenarios(specs, config.flight)
    if not options.resume:
        (output / TABLE_NAME).unlink(missing_ok=True)
        (output / runner.PLANS_NAME).unlink(missing_ok=True)
    print(f'{path.name}: {len(specs)} tasks ({", ".join(methods)}) on {options.workers} '
          f'workers, output {output}', flush=True)
    with runner.campaign_client(None, options.workers) as client:
        outcome = runner.run_campaign(specs, config.flight, output, client)
    rows = outcome.rows
    write_report(rows, output, title=f'bench_scenarios ({path.stem})', wall_s=outcome.wall_s)
    summary = method_summary(rows)
    for method, figures in summary.items():
        print(f'{method:>13}: {figures["count"]} runs, success {figures["success"]:.3f}, '
              f'held {figures["success_held"]:.3f} ({figures["arrival_only"]} by arrival), '
              f'final error p50 {figures["final_error_p50_m"]:.3f} m, '
              f'p95 {figures["final_error_p95_m"]:.3f} m, CPU p50 {figures["cpu_p50_s"]:.2f} s, '
              f'raised {figures["raised"]}')
    print('budgets (what bounds the computation of each method in these flights):')
    for method, figures in summary.items():
        print(f'{method:>13}: {figures["budget"] or "not reported"}')
    print('success per class (reached at T · held; "by arrival": flights whose fault set '
          'cannot hold a position):')
    for line in class_lines(rows, methods_of(rows)):
        print(line)
    keys = {}
    for row in rows:
        keys.setdefault(scenario_key(row), []).append(row)
    feasible = [k for k, group in keys.items()
                if all(r['feasible'] != 'false' and not r['exception'] for r in group)]
    infeasible = [k for k, group in keys.items()
                  if any(r['feasible'] == 'false' for r in group)]
    print(f'table {output / TABLE_NAME}, report {output / "report.md"}', flush=True)
    for method, figures in summary.items():
        print(f'BENCH scenarios_success_{method} {figures["success"]:.3f}')
        print(f'BENCH scenarios_success_held_{method} {figures["success_held"]:.3f}')
    for method, figures in summary.items():
        print(f'BENCH scenarios_upright_{method} {figures["upright"]:.3f}')
    for method, figures in summary.items():
        print(f'BENCH scenarios_cpu_s_p50_{method} {figures["cpu_p50_s"]:.2f}')
    for method, figures in summary.items():
        print(f'BENCH scenarios_final_error_p95_m_{method} {figures["final_error_p95_m"]:.3f}')
    if 'recovery' in summary:
        # Over the recovery's flights of every vehicle, from the fault on.
        print(f'BENCH scenarios_max_tilt_deg_p95 {summary["recovery"]["max_tilt_deg_p95"]:.2f}')
        print(f'BENCH scenarios_depth_error_m_p95 '
              f'{summary["recovery"]["depth_error_m_p95"]:.3f}')
    default_name = load_default_vehicle().name
    for vehicle in config.vehicle_names:
        mine = [row for row in rows if row.get('vehicle', '') == vehicle]
        vehicle_lines(mine, vehicle or default_name)
    print(f'BENCH scenarios_worst_class_margin {worst_class_margin(rows):.3f}')
    print(f'BENCH scenarios_worst_class_margin_held '
          f'{worst_class_margin(rows, criterion="held"):.3f}')
    if 'mpc' in summary:
        print(f'BENCH scenarios_worst_class_margin_vs_mpc '
              f'{worst_class_margin(rows, rivals=("mpc",)):.3f}')
        print(f'BENCH scenarios_worst_class_margin_vs_mpc_held '
              f'{worst_class_margin(rows, rivals=("mpc",), criterion="held"):.3f}')
    print(f'BENCH scenarios_count {len(feasible)}')
    print(f'BENCH scenarios_infeasible {len(infeasible)}')
    print(f'BENCH scenarios_raised {outcome.failed}')
    first = first_plan_success(rows)
    if math.isfinite(first):
        print(f'BENCH first_plan_success_usable_faults {first:.3f}')
    for method, suffix in (('paper_refined', ''), ('paper', '_paper')):
        errors = selected_policy_errors(rows, method)
        if errors:
            print(f'BENCH plan_noiseless_final_error_m_p50_scenarios{suffix} '
                  f'{np.median(errors):.4f}')
            print(f'BENCH plan_noiseless_final_error_m_p95_scenarios{suffix} '
                  f'{np.percentile(errors, 95):.4f}')
    if options.detection == 'monitor':
        times, other_kind = detection_figures(rows)
        if times:
            print(f'BENCH scenarios_detection_s_p50 {np.median(times):.2f}')
            print(f'BENCH scenarios_detection_s_p95 {np.percentile(times, 95):.2f}')
        print(f'BENCH scenarios_first_isolation_other_kind {other_kind:.3f}')
    print(f'BENCH scenarios_wall_s {outcome.wall_s:.0f}')


if __name__ == '__main__':
    main()
