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
Benchmark of issue #30 item 5: the double-fault classes, on the campaign runner.

config/campaign_double_faults.yaml (28 scenarios, re-allocation and the recovery), then the
BlueROV2 Heavy's config/campaign_double_faults_bluerov2.yaml, flown as bench_scenarios flies its
matrix (core/recovery/closed_loop.py, Dask LocalCluster). BENCH lines (the BlueROV2's end in
_bluerov2_heavy):
  scenarios_success_<method>_double_faults, scenarios_success_held_<method>_double_faults
    (scenarios_success_recovery_double_faults, scenarios_success_reallocation_double_faults,
    ...): share of the feasible scenarios reached at T (held: and held where the set can hold);
  scenarios_infeasible_double_faults: scenarios whose fault set leaves the plane unsteerable;
  scenarios_infeasible_reported: of those, the recovery flights that said so (failed with an
    'infeasible' reason naming the lost directions and the fallback flown); the target is all
    of them, none counted as a success or a miss;
  scenarios_wall_s_double_faults.
Target (#30): success_recovery_double_faults >= 0.90 and infeasible_reported equal to
infeasible_double_faults.
"""

import argparse
import os
from pathlib import Path

from auv_fault_recovery.campaign import runner
from auv_fault_recovery.campaign.grid import bundled_config_path, expand, load_campaign_config
from auv_fault_recovery.campaign.report import class_lines, method_summary, methods_of
from auv_fault_recovery.campaign.results import TABLE_NAME
from auv_fault_recovery.core.model import load_default_vehicle


def reported_infeasible(row: dict) -> bool:
    """Return whether a flight of an unsteerable set said so: the reason and the fallback."""
    error = row.get('error', '')
    return error.startswith('infeasible') and 'lost directions' in error and \
        'fallback (' in error


CONFIGS = ('campaign_double_faults.yaml', 'campaign_double_faults_bluerov2.yaml')


def main() -> None:
    """Run the double-fault campaign of each bundled vehicle and print the BENCH lines."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--workers', type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument('--output', type=Path, default=Path('results') / 'bench_double_faults')
    options = parser.parse_args()
    for name in CONFIGS:
        fly_campaign(bundled_config_path(name), options)


def fly_campaign(path: Path, options) -> None:
    """Fly one double-fault campaign; its lines end in _<vehicle> but for the Girona 500's."""
    names = load_default_vehicle().thruster_names
    config = load_campaign_config(path, names)
    suffix = f'_{config.vehicle_name}' if config.vehicle_name else ''
    output = options.output / path.stem
    specs = expand(config, runner.flight_methods(config.flight, config.methods), names)
    runner.check_scenarios(specs, config.flight)
    (output / TABLE_NAME).unlink(missing_ok=True)
    print(f'{path.name}: {len(specs)} tasks on {options.workers} workers, output {output}',
          flush=True)
    with runner.campaign_client(None, options.workers) as client:
        outcome = runner.run_campaign(specs, config.flight, output, client)
    rows = outcome.rows
    for line in class_lines(rows, methods_of(rows)):
        print(line)
    for row in rows:
        if row['method'] == 'recovery' and row['feasible'] == 'false':
            print(f'infeasible: {row["faults"]} ({row["start"]}, {row["condition"]}): '
                  f'{row["error"]}')
    summary = method_summary(rows)
    for method, figures in summary.items():
        print(f'BENCH scenarios_success_{method}_double_faults{suffix} '
              f'{figures["success"]:.3f}')
        print(f'BENCH scenarios_success_held_{method}_double_faults{suffix} '
              f'{figures["success_held"]:.3f}')
    infeasible = [row for row in rows if row['method'] == 'recovery' and
                  row['feasible'] == 'false']
    print(f'BENCH scenarios_infeasible_double_faults{suffix} {len(infeasible)}')
    print(f'BENCH scenarios_infeasible_reported{suffix} '
          f'{sum(reported_infeasible(row) for row in infeasible)}')
    print(f'BENCH scenarios_raised_double_faults{suffix} {outcome.failed}')
    print(f'BENCH scenarios_wall_s_double_faults{suffix} {outcome.wall_s:.0f}')


if __name__ == '__main__':
    main()
