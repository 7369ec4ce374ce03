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

Written to the output folder: success_heatmap.png and held_heatmap.png (scenario class x
method: share of the feasible scenarios that reached the goal at T, and that held it, the
stricter criterion of core/recovery/closed_loop.py), final_error.png (final-error distribution
per method), compute_time.png (histogram of the flights' CPU per method), summary.json and
report.md (the figures, the per-method and per-class tables on both criteria with the
budgets, the tilt and depth error p95 per method and per class (results.csv's max_tilt_deg and
max_depth_error_m, from the fault on), and the worst scenarios with the command that replays
each one in `make demo`).
Infeasible scenarios and scenarios that raised are counted apart and left out of the shares;
a class whose fault sets cannot hold a position (holds_position false: stuck sway) is scored
by the arrival on both criteria, and the tables say how many of its flights are.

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
PREFERRED_ORDER = ('none', 'reallocation', 'top1', 'paper', 'paper_refined', 'recovery', 'mpc')
RIVALS = ('reallocation', 'top1', 'paper', 'paper_refined')
CRITERIA = ('reached', 'held')     # arrival at T; held (closed_loop.py's stricter criterion)
# A flight whose largest |roll| or |pitch| from the fault on stays within this stayed upright
# (issue #29): reached and held score the plane only, and a vehicle that rolled over on its way
# (the unbounded NMPC on the BlueROV2, 179 deg) still counted as reached. 45 deg: ours, past
# any attitude at which a vehicle's sensors and payload still do their job.
UPRIGHT_TILT_DEG = 45.0


def methods_of(rows) -> list:
    """Return the methods present, in the order of the issue's comparison."""
    present = {row['method'] for row in rows}
    return [m for m in PREFERRED_ORDER if m in present] + \
        sorted(present - set(PREFERRED_ORDER))


def flown(rows) -> list:
    """Return the rows that count for the shares: feasible and without error."""
    return [row for row in rows if not row['exception'] and row['feasible'] != 'false']


def _check_criterion(criterion: str) -> None:
    if criterion not in CRITERIA:
        raise ValueError(f'criterion must be one of {CRITERIA}, got {criterion!r}')


def scored(rows, criterion: str = 'reached') -> list:
    """Return the flown rows that count for `criterion` (a flight may not report `held`)."""
    _check_criterion(criterion)
    if criterion == 'reached':
        return flown(rows)
    return [row for row in flown(rows) if (row.get(criterion) or '').strip()]


def success_by(rows, key, criterion: str = 'reached') -> dict:
    """Return {(key(row), method): (successes, count)} over the flown rows, by `criterion`."""
    table: dict = {}
    for row in scored(rows, criterion):
        cell = table.setdefault((key(row), row['method']), [0, 0])
        cell[0] += as_bool(row[criterion])
        cell[1] += 1
    return {k: tuple(v) for k, v in table.items()}


def arrival_only(rows) -> dict:
    """Return {(scenario class, method): flights scored by the arrival (holds_position false)}."""
    counts: dict = {}
    for row in scored(rows, 'held'):
        if not as_bool(row.get('holds_position', 'true') or 'true'):
            key = (row['scenario_class'], row['method'])
            counts[key] = counts.get(key, 0) + 1
    return counts


def budgets_of(rows) -> dict:
    """Return {method: its budget text(s) as flown, '; '-joined when they differ}."""
    found: dict = {}
    for row in flown(rows):
        text = row.get('budget', '')
        if text and text not in found.setdefault(row['method'], []):
            found[row['method']].append(text)
    return {method: ' | '.join(texts) for method, texts in found.items()}


def upright_share(rows) -> float:
    """Return the share of the rows reporting a tilt that stayed within UPRIGHT_TILT_DEG."""
    tilts = [as_float(row.get('max_tilt_deg', '')) for row in rows]
    tilts = [t for t in tilts if math.isfinite(t)]
    return sum(t <= UPRIGHT_TILT_DEG for t in tilts) / len(tilts) if tilts else math.nan


def _percentile(values, q: float) -> float:
    """Return the q-th percentile of the finite values, NaN when there is none."""
    values = np.array([v for v in values if math.isfinite(v)])
    return float(np.percentile(values, q)) if values.size else math.nan


def method_summary(rows) -> dict:
    """
    Return per method: count, success shares, errors, compute and CPU p50, the budget.

    Success on both criteria (reached; held, over the rows that report it, with how many of
    them were scored by the arrival), final error mean/p50/p95, the plan requests' wall time
    p50 (compute_p50_s), the whole flight's CPU p50 (cpu_p50_s) and the budget text.
    """
    summary = {}
    budgets = budgets_of(rows)
    for method in methods_of(rows):
        mine = [row for row in flown(rows) if row['method'] == method]
        errors = np.array([as_float(row['final_error_m']) for row in mine])
        errors = errors[np.isfinite(errors)]
        held = scored(mine, 'held')
        summary[method] = {
            'count': len(mine),
            'success': (sum(as_bool(row['reached']) for row in mine) / len(mine)
                        if mine else math.nan),
            'success_held': (sum(as_bool(row['held']) for row in held) / len(held)
                             if held else math.nan),
            'arrival_only': sum(1 for row in held
                                if not as_bool(row.get('holds_position') or 'true')),
            'final_error_mean_m': float(errors.mean()) if errors.size else math.nan,
            'final_error_p50_m': float(np.percentile(errors, 50)) if errors.size else math.nan,
            'final_error_p95_m': float(np.percentile(errors, 95)) if errors.size else math.nan,
            'compute_p50_s': _percentile((as_float(row['compute_s']) for row in mine), 50),
            'cpu_p50_s': _percentile((as_float(row.get('cpu_s', '')) for row in mine), 50),
            'max_tilt_deg_p95': _percentile(
                (as_float(row.get('max_tilt_deg', '')) for row in mine), 95),
            'depth_error_m_p95': _percentile(
                (as_float(row.get('max_depth_error_m', '')) for row in mine), 95),
            'upright': upright_share(mine),
            'budget': budgets.get(method, ''),
            'raised': sum(1 for row in rows if row['method'] == method and row['exception']),
            'infeasible': sum(1 for row in rows if row['method'] == method and
                              not row['exception'] and row['feasible'] == 'false'),
        }
    return summary


def worst_class_margin(rows, method: str = 'recovery', rivals: tuple = RIVALS,
                       criterion: str = 'reached') -> float:
    """
    Return min over scenario classes of success(method) - max(success of the rivals present).

    By `criterion` (reached or held); NaN when the method or no rival was flown in any class.
    """
    cells = success_by(rows, lambda row: row['scenario_class'], criterion)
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


def _figure_heatmap(rows, methods, path: Path, title: str, criterion: str = 'reached') -> None:
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot
    cells = success_by(rows, lambda row: row['scenario_class'], criterion)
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
    label = f'share within {REACH_RADIUS_M:g} m' + (' and held' if criterion == 'held' else '')
    figure.colorbar(image, ax=axes, label=label)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    pyplot.close(figure)


def write_heatmap(rows, path: str | Path, title: str = 'success by scenario class',
                  criterion: str = 'reached') -> Path:
    """Write the success heat-map (scenario class x method) by `criterion` to `path`."""
    path = Path(path)
    _check_criterion(criterion)
    _figure_heatmap(rows, methods_of(rows), path, title, criterion)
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
        times = np.array([as_float(r.get('cpu_s', '')) for r in kept if r['method'] == method])
        times = times[np.isfinite(times)]
        if times.size:
            axes.hist(times, bins=30, histtype='step', label=method)
    axes.set_xlabel('CPU of one flight (everything the method computed), s')
    axes.set_ylabel('scenarios')
    axes.set_title('whole-flight CPU per method', fontsize=10)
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


def class_lines(rows, methods) -> list:
    """Return the markdown table of success per scenario class and method, both criteria."""
    reached = success_by(rows, lambda row: row['scenario_class'])
    held = success_by(rows, lambda row: row['scenario_class'], 'held')
    arrival = arrival_only(rows)
    classes = sorted({c for c, _ in reached})
    lines = ['| class | ' + ' | '.join(methods) + ' |', '|---|' + '---|' * len(methods)]
    for scenario_class in classes:
        cells = []
        for method in methods:
            key = (scenario_class, method)
            if key not in reached:
                cells.append('')
                continue
            s, n = reached[key]
            text = f'{s}/{n}'
            if key in held:
                text += f' · held {held[key][0]}/{held[key][1]}'
                if arrival.get(key):
                    text += f' ({arrival[key]} by arrival)'
            cells.append(text)
        lines.append(f'| {scenario_class} | ' + ' | '.join(cells) + ' |')
    return lines


def attitude_by_class(rows) -> dict:
    """
    Return {(scenario class, method): (tilt p95 deg, depth error p95 m)} over the flown rows.

    From the rows' max_tilt_deg and max_depth_error_m (each flight's largest tilt and depth
    error from the fault on, core/recovery/closed_loop.py); a cell none of whose rows has either
    figure is left out.
    """
    groups: dict = {}
    for row in flown(rows):
        groups.setdefault((row['scenario_class'], row['method']), []).append(row)
    cells = {}
    for key, mine in groups.items():
        tilt = _percentile((as_float(row.get('max_tilt_deg', '')) for row in mine), 95)
        depth = _percentile((as_float(row.get('max_depth_error_m', '')) for row in mine), 95)
        if math.isfinite(tilt) or math.isfinite(depth):
            cells[key] = (tilt, depth)
    return cells


def class_attitude_lines(rows, methods) -> list:
    """Return the markdown table of tilt p95 · depth error p95 per class and method, or []."""
    cells = attitude_by_class(rows)
    if not cells:
        return []
    lines = ['| class | ' + ' | '.join(methods) + ' |', '|---|' + '---|' * len(methods)]
    for scenario_class in sorted({c for c, _ in cells}):
        texts = []
        for method in methods:
            tilt, depth = cells.get((scenario_class, method), (math.nan, math.nan))
            texts.append('' if (scenario_class, method) not in cells else
                         f'{_number(tilt, ".1f")} deg · {_number(depth)} m')
        lines.append(f'| {scenario_class} | ' + ' | '.join(texts) + ' |')
    return lines


def write_report(rows, output: str | Path, title: str = 'recovery campaign',
                 wall_s: float | None = None) -> Path:
    """Write the figures, summary.json and report.md for `rows` to `output`; return report.md."""
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    rows = list(rows)
    methods = methods_of(rows)
    summary = method_summary(rows)
    margin = worst_class_margin(rows)
    margin_held = worst_class_margin(rows, criterion='held')
    _figure_heatmap(rows, methods, output / 'success_heatmap.png', f'{title}: success')
    _figure_heatmap(rows, methods, output / 'held_heatmap.png', f'{title}: held', 'held')
    _figure_distributions(rows, methods, output)
    doc = {'scenarios': len(rows), 'raised': sum(1 for r in rows if r['exception']),
           'infeasible': sum(1 for r in rows
                             if not r['exception'] and r['feasible'] == 'false'),
           'worst_class_margin': margin, 'worst_class_margin_held': margin_held,
           'wall_s': wall_s, 'methods': summary}
    (output / 'summary.json').write_text(json.dumps(_json_ready(doc), indent=1) + '\n')
    lines = [f'# {title}', '',
             f'{len(rows)} scenarios (one method, one seed each); {doc["raised"]} raised, '
             f'{doc["infeasible"]} infeasible (both left out of the shares). Success: final '
             f'error within {REACH_RADIUS_M:g} m at the mission end T; held: that, and where '
             f'the thrusters left can hold a position, within {REACH_RADIUS_M:g} m over the '
             f'last seconds before T and nearly stopped at T (core/recovery/closed_loop.py: '
             f'HOLD_WINDOW_S, HOLD_SPEED_MPS); the flights whose fault set cannot hold (stuck '
             f'sway) are scored by the arrival on both ("by arrival"). CPU: everything the '
             f'method computed in the flight (plans, solves, control), p50 over its flights; '
             f'compute: the wall time of its plan requests. Tilt and depth error: each '
             "flight's largest |roll| or |pitch| and largest distance from its start depth, "
             'from the fault on, p95 over its flights.', '',
             '| method | scenarios | success | held | by arrival | final error mean (m) | '
             'p50 (m) | p95 (m) | tilt p95 (deg) | depth error p95 (m) | CPU p50 (s) | '
             'compute p50 (s) | raised | infeasible | budget |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    for method, s in summary.items():
        lines.append(f'| {method} | {s["count"]} | {_number(s["success"], ".1%")} | '
                     f'{_number(s["success_held"], ".1%")} | {s["arrival_only"]} | '
                     f'{_number(s["final_error_mean_m"])} | {_number(s["final_error_p50_m"])} '
                     f'| {_number(s["final_error_p95_m"])} | '
                     f'{_number(s["max_tilt_deg_p95"], ".1f")} | '
                     f'{_number(s["depth_error_m_p95"])} | {_number(s["cpu_p50_s"], ".2f")} | '
                     f'{_number(s["compute_p50_s"])} | {s["raised"]} | {s["infeasible"]} | '
                     f'{s["budget"]} |')
    lines += ['', f'Worst class margin, success(recovery) - max({", ".join(RIVALS)}) over '
              f'fault type x start x condition: {_number(margin)} (reached), '
              f'{_number(margin_held)} (held)', '',
              '## Success per class (reached at T · held)', '']
    lines += class_lines(rows, methods)
    attitude = class_attitude_lines(rows, methods)
    if attitude:
        lines += ['', '## Tilt and depth error per class (p95 over the flights, from the '
                  'fault on: tilt deg · depth error m)', ''] + attitude
    lines += ['', '![success](success_heatmap.png)', '', '![held](held_heatmap.png)', '',
              '![final error](final_error.png)', '', '![CPU](compute_time.png)', '']
    focus = 'recovery' if 'recovery' in methods else None
    lines += [f'## Worst scenarios{f" of {focus}" if focus else ""}', '',
              '| scenario | final error (m) | reached | held | replans | strategy | '
              'first told | error | replay |',
              '|---|---|---|---|---|---|---|---|---|']
    for row in worst_rows(rows, focus):
        error = _number(as_float(row['final_error_m']))
        lines.append(f'| {row["scenario_id"]} | {error} | {row["reached"]} | '
                     f'{row.get("held", "")} | {row["replans"]} | {row["strategy"]} | '
                     f'{first_told(row)} | {row["error"] or row["exception"]} | '
                     f'`{replay_command(row)}` |')
    path = output / 'report.md'
    path.write_text('\n'.join(lines) + '\n')
    return path
