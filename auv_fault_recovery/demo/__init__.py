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
The recovery demo (`make demo`, `recovery_demo`): thrusters fail; the vehicle recovers.

Three processes, one per node, on loopback DDS in a ROS domain of their own: mock_vehicle_node
(the vehicle, its nominal controller, the clock source at --rtf times real time),
fault_monitor_node and recovery_node (both on sim time). The demo itself is a fourth process
with one rclpy node (the observer) that publishes the goal, breaks the thrusters (one fault, or
any number with --add-fault, each at its time) through the mock vehicle's parameter service, and
records what the nodes publish. The fault monitor isolates the faults, the recovery node holds
while it plans, then flies the selected policy (replanning on its defaults) and reports done; an
unsteerable fault set makes it fail at once and fly its fallback (infeasible_action). The demo
analyses the run, compares it with the baselines under the mock vehicle's real conditions,
prints the summary and writes the report (default results/demo-<date>-<time>). The last printed
line is always the RESULT line (summary.py). Exit codes (scenario.py): 0 the vehicle reached the
goal; 1 it did not, or the run failed; 2 a usage error; 3 the fault set was infeasible and the
fallback flew.

One job per module:
  scenario.py      the command line, the mission's constants, each node's parameters;
  processes.py     the node processes and their environment (loopback, the domain id lock);
  observer.py      the demo's rclpy node: goal, fault injection, parameters, recordings;
  mission.py       the run: start-up, goal, fault, progress, its end;
  attitude.py      the odometry rows, trajectory.csv's rows, the tilt and the depth error;
  analysis.py      the run's measurements: detection, planning, outcome, success, attitude;
  comparison.py    the plan's candidates re-run and the comparison (a)-(e) under the mock's
                   conditions;
  figures.py       the figures;
  summary.py       the printed tables, summary and RESULT line;
  report_files.py  results.json, the CSV files and the figures in the report folder.
"""

import sys
import time
import traceback
from typing import Any

from auv_fault_recovery.demo import comparison, mission, summary
from auv_fault_recovery.demo.analysis import analyse_run
from auv_fault_recovery.demo.processes import ros_environment
from auv_fault_recovery.demo.report_files import write_report
from auv_fault_recovery.demo.scenario import build_parser, default_output, EXIT_INFEASIBLE, \
    EXIT_MISSED, EXIT_REACHED, parse_args

# build_parser: what test/test_campaign.py (a campaign's replay command) imports from here.
__all__ = ['build_parser', 'main']


def report_run(record: dict, result: dict, args, output, names: tuple) -> None:
    """Analyse the plan, print the summary and the comparison, write the report files."""
    started = time.monotonic()
    analysis = None
    try:
        analysis = comparison.analyse_plan(record, result, jobs=args.jobs,
                                           comparison=not args.no_report,
                                           mpc_runs=args.mpc_runs)
    except (ValueError, KeyError) as error:
        print(f'recovery_demo: no analysis of the plan: {error}', flush=True)
    summary.print_summary(record, result, args, names, analysis)
    summary.print_comparison(analysis, record)
    files = write_report(output, record, result, vars(args), analysis,
                         figures=not args.no_report)
    print(f'\nreport ({time.monotonic() - started:.1f} s): {output}')
    for name in files:
        print(f'  {name}')


def chosen_vehicle(argv: list[str]):
    """
    Return the vehicle of --vehicle FILE (the bundled Girona 500 without it).

    Read before the other options, whose thrusters are that vehicle's; a file that does not load
    is a usage error (exit 2) with the reason.
    """
    import argparse
    from auv_fault_recovery.core.model import load_default_vehicle, load_vehicle_config
    first = argparse.ArgumentParser(add_help=False)
    first.add_argument('--vehicle', default=None)
    known, _ = first.parse_known_args(argv)
    if known.vehicle is None:
        return load_default_vehicle()
    try:
        return load_vehicle_config(known.vehicle)
    except ValueError as error:
        print(f'recovery_demo: error: --vehicle: {error}', file=sys.stderr)
        raise SystemExit(2) from None


def main(argv: list[str] | None = None) -> int:
    """Run the demo; return its exit code (0: the vehicle reached the goal; scenario.py)."""
    result: dict[str, Any] = {'reached': False}
    argv = sys.argv[1:] if argv is None else argv
    try:
        vehicle = chosen_vehicle(argv)
        args = parse_args(argv, vehicle.thruster_names,
                          (vehicle.command_min, vehicle.command_max))
    except SystemExit as stop:
        if stop.code:       # a usage error (argparse printed it): the RESULT line still ends
            print(summary.result_line(result), flush=True)
        return int(stop.code or 0)
    output = (args.output or default_output()).resolve()
    output.mkdir(parents=True, exist_ok=True)
    complete = False
    try:
        with ros_environment() as domain_id:
            print(f'recovery_demo: ROS_DOMAIN_ID={domain_id}, discovery LOCALHOST; output '
                  f'{output}', flush=True)
            record = mission.run(args, output, vehicle)
            record['ros_domain_id'] = domain_id
        result = analyse_run(record)
        report_run(record, result, args, output, vehicle.thruster_names)
        complete = True
    except KeyboardInterrupt:
        print('\nrecovery_demo: interrupted', flush=True)
        result['reached'] = False
    except Exception:  # noqa: B902 - the RESULT line must still come last
        traceback.print_exc()
        print('recovery_demo: failed with the error above', flush=True)
    print(summary.result_line(result), flush=True)
    if complete and result.get('reached'):
        return EXIT_REACHED
    return EXIT_INFEASIBLE if complete and result.get('infeasible') else EXIT_MISSED
