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
The campaign report, beside the table: figures, the summary and the worst scenarios.

Written to the output folder: success_heatmap.png (scenario class x method: share of the
feasible scenarios that reached the goal), final_error.png (final-error distribution per
method), compute_time.png (histogram of the flights' compute time per method), summary.json
and report.md (the figures, the per-method table, and the worst scenarios with the command
that replays each one in `make demo`). Infeasible scenarios and scenarios that raised are
counted apart and left out of the shares.

Replay: the demo flies the recovery node (the `recovery` method; its comparison table adds the
baselines) from its own start: cruising at the goal, fault 4.5 s in, the demo's default, or
from rest, approximated by a fault 0.1 s after the goal is sent (the demo has no start at
rest). The mismatch conditions go to the mock vehicle (--mock-param), the overrides to the
recovery node (--recovery-param).
"""

import json
import math
from pathlib import Path
import shlex

from auv_fault_recovery.campaign.results import as_bool, as_float, extra_fields
import numpy as np

REACH_RADIUS_M = 0.2          # success radius of the demo and the benches [shared/REFERENCE.md]
DEMO_COMMAND_NOISE = 0.02     # the mock vehicle's default command_noise_std
REST_FAULT_TIME_S = 0.1       # the demo's closest to a fault at rest
WORST_COUNT = 10
PREFERRED_ORDER = ('none', 'reallocation', 'top1', 'paper', 'recovery', 'mpc')


def methods_of(rows) -> list:
    """Return the methods present, in the order of the issue's comparison."""
    present = {row['method'] for row in rows}
    return [m for m in PREFERRED_ORDER if m in present] + \
        sorted(present - set(PREFERRED_ORDER))


def flown(rows) -> list:
    """Return the rows that count for the shares: feasible and without error."""
    return [row for row in rows if not row['exception'] and row['feasible'] != 'false']


def success_by(rows, key) -> dict:
    """Return {(key(row), method): (successes, count)} over the flown rows."""
    table: dict = {}
    for row in flown(rows):
        cell = table.setdefault((key(row), row['method']), [0, 0])
        cell[0] += as_bool(row['reached'])
        cell[1] += 1
    return {k: tuple(v) for k, v in table.items()}


def method_summary(rows) -> dict:
    """Return per method: count, success share, final error mean/p50/p95, compute p50."""
    summary = {}
    for method in methods_of(rows):
        mine = [row for row in flown(rows) if row['method'] == method]
        errors = np.array([as_float(row['final_error_m']) for row in mine])
        errors = errors[np.isfinite(errors)]
        compute = np.array([as_float(row['compute_s']) for row in mine])
        compute = compute[np.isfinite(compute)]
        summary[method] = {
            'count': len(mine),
            'success': (sum(as_bool(row['reached']) for row in mine) / len(mine)
                        if mine else math.nan),
            'final_error_mean_m': float(errors.mean()) if errors.size else math.nan,
            'final_error_p50_m': float(np.percentile(errors, 50)) if errors.size else math.nan,
            'final_error_p95_m': float(np.percentile(errors, 95)) if errors.size else math.nan,
            'compute_p50_s': float(np.percentile(compute, 50)) if compute.size else math.nan,
            'raised': sum(1 for row in rows if row['method'] == method and row['exception']),
            'infeasible': sum(1 for row in rows if row['method'] == method and
                              not row['exception'] and row['feasible'] == 'false'),
        }
    return summary


def worst_class_margin(rows, method: str = 'recovery',
                       rivals: tuple = ('reallocation', 'top1', 'paper')) -> float:
    """
    Return min over scenario classes of success(method) - max(success of the rivals present).

    NaN when the method or no rival was flown in any class.
    """
    cells = success_by(rows, lambda row: row['scenario_class'])
    margins = []
    for scenario_class in sorted({c for c, _ in cells}):
        mine = cells.get((scenario_class, method))
        others = [cells[(scenario_class, r)] for r in rivals if (scenario_class, r) in cells]
        if mine is None or not others:
            continue
        margins.append(mine[0] / mine[1] - max(s / n for s, n in others))
    return min(margins) if margins else math.nan


def replay_command(row: dict) -> str:
    """Return the `make demo` command that replays a scenario's row (see the docstring)."""
    args = ['--thruster', row['thruster'], '--fault', row['fault_type']]
    if row['fault_type'] in ('partial', 'stuck'):
        args += ['--fault-value', f'{as_float(row["fault_value"]):g}']
    args += ['--goal', f'{as_float(row["goal_x"]):g}', f'{as_float(row["goal_y"]):g}',
             '--seed', row['seed']]
    if row['start'] == 'rest':
        args += ['--fault-time', f'{REST_FAULT_TIME_S:g}']
    for name, column in (('damping_scale', 'damping_scale'), ('thrust_scale', 'thrust_scale'),
                         ('current_north', 'current_north'), ('current_east', 'current_east')):
        value = as_float(row[column])
        default = 1.0 if name.endswith('scale') else 0.0
        if math.isfinite(value) and value != default:
            args += ['--mock-param', f'{name}={value:g}']
    noise = as_float(row['command_noise_std'])
    if math.isfinite(noise) and noise != DEMO_COMMAND_NOISE:
        args += ['--noise', f'{noise:g}']
    for name, value in sorted(json.loads(row['overrides'] or '{}').items()):
        args += ['--recovery-param', f'{name}={value}']
    return f'make demo ARGS={shlex.quote(" ".join(str(a) for a in args))}'


def first_told(row: dict) -> str:
    """Return the fault set the recovery was first told, and when: 'sway dead, 0.40 s'."""
    extra = extra_fields(row)
    told, after = extra.get('first_isolation') or '', extra.get('detection_s')
    if not told or after is None or not math.isfinite(float(after)):
        return ''
    return f'{told}, {float(after):.2f} s'


def worst_rows(rows, method: str | None = None, count: int = WORST_COUNT) -> list:
    """Return the worst rows: those that raised, then not reached by final error, descending."""
    candidates = [row for row in rows if method is None or row['method'] == method]
    candidates = [row for row in candidates if row['feasible'] != 'false' or row['exception']]

    def badness(row) -> tuple:
        error = as_float(row['final_error_m'])
        return (1 if row['exception'] else 0, not as_bool(row['reached']),
                error if math.isfinite(error) else math.inf)
    return sorted(candidates, key=badness, reverse=True)[:count]


def _figure_heatmap(rows, methods, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot
    cells = success_by(rows, lambda row: row['scenario_class'])
    classes = sorted({c for c, _ in cells})
    share = np.full((len(classes), len(methods)), np.nan)
    for i, scenario_class in enumerate(classes):
        for j, method in enumerate(methods):
            if (scenario_class, method) in cells:
                s, n = cells[(scenario_class, method)]
                share[i, j] = s / n
    figure, axes = pyplot.subplots(figsize=(1.3 * len(methods) + 3.5,
                                            0.38 * len(classes) + 1.6))
    image = axes.imshow(share, vmin=0.0, vmax=1.0, cmap='RdYlGn', aspect='auto')
    for i in range(len(classes)):
        for j in range(len(methods)):
            if np.isfinite(share[i, j]):
                s, n = cells[(classes[i], methods[j])]
                axes.text(j, i, f'{share[i, j]:.0%}\n{s}/{n}', ha='center', va='center',
                          fontsize=7)
    axes.set_xticks(range(len(methods)), methods)
    axes.set_yticks(range(len(classes)), classes, fontsize=8)
    axes.set_title(title, fontsize=10)
    figure.colorbar(image, ax=axes, label=f'share within {REACH_RADIUS_M:g} m')
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    pyplot.close(figure)


def write_heatmap(rows, path: str | Path, title: str = 'success by scenario class') -> Path:
    """Write the success heat-map (scenario class x method) to `path`."""
    path = Path(path)
    _figure_heatmap(rows, methods_of(rows), path, title)
    return path


def _figure_distributions(rows, methods, output: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot
    kept = flown(rows)
    errors = [np.array([as_float(r['final_error_m']) for r in kept if r['method'] == m])
              for m in methods]
    errors = [np.maximum(e[np.isfinite(e)], 1e-4) for e in errors]
    figure, axes = pyplot.subplots(figsize=(1.2 * len(methods) + 3, 4))
    present = [k for k, e in enumerate(errors) if e.size]
    if present:
        axes.boxplot([errors[k] for k in present], positions=present, whis=(5, 95))
    axes.axhline(REACH_RADIUS_M, color='tab:green', linestyle='--', linewidth=1,
                 label=f'{REACH_RADIUS_M:g} m')
    axes.set_yscale('log')
    axes.set_xticks(range(len(methods)), methods)
    axes.set_ylabel('final error, m (whiskers 5-95 %)')
    axes.set_title('final error per method (feasible scenarios)', fontsize=10)
    axes.legend(loc='upper right', fontsize=8)
    figure.tight_layout()
    figure.savefig(output / 'final_error.png', dpi=110)
    pyplot.close(figure)
    figure, axes = pyplot.subplots(figsize=(6, 4))
    for method in methods:
        times = np.array([as_float(r['compute_s']) for r in kept if r['method'] == method])
        times = times[np.isfinite(times)]
        if times.size:
            axes.hist(times, bins=30, histtype='step', label=method)
    axes.set_xlabel('compute time of one flight, s')
    axes.set_ylabel('scenarios')
    axes.set_title('compute time per method', fontsize=10)
    axes.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(output / 'compute_time.png', dpi=110)
    pyplot.close(figure)


def _json_ready(value):
    """Return value with non-finite floats as None (JSON has no NaN)."""
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _number(value: float, spec: str = '.3f') -> str:
    return '' if not math.isfinite(value) else format(value, spec)


def write_report(rows, output: str | Path, title: str = 'recovery campaign',
                 wall_s: float | None = None) -> Path:
    """Write the figures, summary.json and report.md for `rows` to `output`; return report.md."""
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    rows = list(rows)
    methods = methods_of(rows)
    summary = method_summary(rows)
    margin = worst_class_margin(rows)
    _figure_heatmap(rows, methods, output / 'success_heatmap.png', f'{title}: success')
    _figure_distributions(rows, methods, output)
    doc = {'scenarios': len(rows), 'raised': sum(1 for r in rows if r['exception']),
           'infeasible': sum(1 for r in rows
                             if not r['exception'] and r['feasible'] == 'false'),
           'worst_class_margin': margin, 'wall_s': wall_s, 'methods': summary}
    (output / 'summary.json').write_text(json.dumps(_json_ready(doc), indent=1) + '\n')
    lines = [f'# {title}', '',
             f'{len(rows)} scenarios (one method, one seed each); {doc["raised"]} raised, '
             f'{doc["infeasible"]} infeasible (both left out of the shares). Success: final '
             f'error within {REACH_RADIUS_M:g} m.', '',
             '| method | scenarios | success | final error mean (m) | p50 (m) | p95 (m) | '
             'compute p50 (s) | raised | infeasible |',
             '|---|---|---|---|---|---|---|---|---|']
    for method, s in summary.items():
        lines.append(f'| {method} | {s["count"]} | {_number(s["success"], ".1%")} | '
                     f'{_number(s["final_error_mean_m"])} | {_number(s["final_error_p50_m"])} '
                     f'| {_number(s["final_error_p95_m"])} | {_number(s["compute_p50_s"])} | '
                     f'{s["raised"]} | {s["infeasible"]} |')
    lines += ['', f'Worst class margin, success(recovery) - max(reallocation, top1, paper) '
              f'over fault type x start x condition: {_number(margin)}', '',
              '![success](success_heatmap.png)', '', '![final error](final_error.png)', '',
              '![compute time](compute_time.png)', '']
    focus = 'recovery' if 'recovery' in methods else None
    lines += [f'## Worst scenarios{f" of {focus}" if focus else ""}', '',
              '| scenario | final error (m) | reached | replans | strategy | first told | '
              'error | replay |',
              '|---|---|---|---|---|---|---|---|']
    for row in worst_rows(rows, focus):
        error = _number(as_float(row['final_error_m']))
        lines.append(f'| {row["scenario_id"]} | {error} | {row["reached"]} | '
                     f'{row["replans"]} | {row["strategy"]} | {first_told(row)} | '
                     f'{row["error"] or row["exception"]} | `{replay_command(row)}` |')
    path = output / 'report.md'
    path.write_text('\n'.join(lines) + '\n')
    return path
