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
The demo's printed output: the tables, the summary of the run, the comparison and RESULT.

The last line the demo prints is always
  RESULT reached=<true|false> final_error_m=<m> detect_s=<s> plan_s=<s> selected=<rank>
  isolated=<true|false> faults=<spec,...> infeasible=<true|false> fallback=<action|none>
  max_tilt_deg=<deg> depth_error_m=<m>
(one line). detect_s: from the first fault to the first report naming one. isolated=false
when the fault monitor did not isolate every fault (none isolated: the nominal controller flew
the mission; detect_s, plan_s and selected are then nan, nan, none). faults: every injected
fault as --add-fault writes it (THRUSTER:KIND[:VALUE]@SECONDS, mission time), comma-separated.
infeasible=true: the fault set left the vehicle unsteerable and the recovery node flew its
fallback, named by fallback= (infeasible_action: surface, hold_depth or stop). max_tilt_deg: the
largest |roll| or |pitch| of the odometry from the first fault to the end, deg; depth_error_m:
the largest distance of its depth from the start depth over the same span, m (attitude.py; nan
without odometry after the fault).
"""

import argparse
import math
from typing import Any, Sequence

from auv_fault_recovery.core.model import describe_faults
from auv_fault_recovery.demo.analysis import FINAL_WINDOW_S, planned_current, \
    REACH_TOLERANCE_M, recovery_plan, wrongly_named
from auv_fault_recovery.demo.scenario import START


def format_table(rows: Sequence[dict], columns: Sequence[tuple]) -> str:
    """
    Return a plain-text table; columns: (header, key, format) with format a str.format spec.

    A missing or non-finite number prints as '-'.
    """
    def cell(row: dict, key: str, spec: str) -> str:
        value = row.get(key)
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            return '-'
        return format(value, spec) if spec else str(value)

    body = [[cell(row, key, spec) for _, key, spec in columns] for row in rows]
    headers = [header for header, _, _ in columns]
    widths = [max([len(h)] + [len(r[i]) for r in body]) for i, h in enumerate(headers)]
    lines = ['  '.join(h.ljust(w) if i == 0 else h.rjust(w)
                       for i, (h, w) in enumerate(zip(headers, widths)))]
    lines.append('  '.join('-' * w for w in widths))
    for r in body:
        lines.append('  '.join(c.ljust(w) if i == 0 else c.rjust(w)
                               for i, (c, w) in enumerate(zip(r, widths))))
    return '\n'.join(lines)


def markdown_table(rows: Sequence[dict], columns: Sequence[tuple]) -> str:
    """Return the same table as format_table, as a Markdown (GitHub) table."""
    def cell(row: dict, key: str, spec: str) -> str:
        value = row.get(key)
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            return '-'
        return format(value, spec) if spec else str(value)

    lines = ['| ' + ' | '.join(h for h, _, _ in columns) + ' |',
             '|' + '|'.join(':---' if i == 0 else '---:' for i in range(len(columns))) + '|']
    for row in rows:
        lines.append('| ' + ' | '.join(cell(row, k, s) for _, k, s in columns) + ' |')
    return '\n'.join(lines)


CANDIDATE_COLUMNS = (
    ('rank', 'rank', 'd'), ('J', 'cost', '.2f'), ('R', 'reward', '.2f'),
    ('C', 'covariance_score', '.3e'), ('R^', 'reward_normalised', '.3f'),
    ('C^', 'covariance_normalised', '.3f'), ('score', 'score', '.3f'),
    ('<=eps', 'share_within_tolerance', '.0%'), ('<=0.2m', 'share_within_near', '.0%'),
    ('err mean m', 'mean_final_error', '.3f'), ('t_eps mean s', 'mean_time_to_target', '.1f'),
)
COMPARISON_COLUMNS = (
    ('method', 'label', ''), ('n', 'runs', 'd'), ('err mean m', 'final_error_mean_m', '.3f'),
    ('err p95 m', 'final_error_p95_m', '.3f'), ('<=eps', 'share_within_tolerance', '.0%'),
    ('<=0.2m', 'share_within_near', '.0%'), ('t to 0.2m s', 'time_to_near_mean_s', '.1f'),
)


def alpha_sweep_rows(plan: dict) -> list:
    """Return the plan's alpha sweep as rows (alpha, selected_rank)."""
    return [{'alpha': float(r['alpha']), 'selected_rank': int(r['selected_rank'])}
            for r in plan.get('alpha_sweep', [])]


def alpha_sweep_text(plan: dict) -> str:
    """Return the alpha sweep as a two-line table, like the paper's Table I."""
    rows = alpha_sweep_rows(plan)
    alphas = ['alpha '] + [f'{r["alpha"]:5.2f}' for r in rows]
    ranks = ['policy'] + [f'{r["selected_rank"]:5d}' for r in rows]
    return '  '.join(alphas) + '\n' + '  '.join(ranks)


def portfolio_text(plan: dict, near: float) -> str:
    """Return what flew: the portfolio's pick among its strategies, or the policy alone."""
    rows = plan.get('portfolio') or []
    chosen = [row for row in rows if row.get('label') == plan.get('portfolio_selected')]
    if not chosen:
        return (f'flown: {plan.get("strategy_label") or "the selected policy"} '
                f'({plan.get("strategy", "open_loop")}; no portfolio scored)')
    sweep = ', '.join(f'{entry["alpha"]:g}: {entry["selected"]}'
                      for entry in plan.get('portfolio_alpha_sweep', []))
    return (f'flown: {chosen[0]["label"]} ({chosen[0]["kind"]}), the portfolio\'s pick among '
            f'{len(rows)} strategies scored on the same noisy runs: score '
            f'{chosen[0]["score"]:.3f}, {chosen[0]["share_within_near"]:.0%} of its runs within '
            f'{near:g} m; by alpha: {sweep}')


def selection_reason(plan: dict, noiseless_errors: Sequence[float] | None = None,
                     near: float = 0.2) -> str:
    """
    Return why the node selected its policy, from the plan's candidate table.

    noiseless_errors: the candidates' noiseless final distances (rank order), to say which
    ones could not be selected (core.planner: a candidate must reach `near` noiselessly).
    """
    rows = plan.get('candidates', [])
    rank = int(plan.get('selected_rank', 0))
    alpha = float(plan.get('alpha', math.nan))
    chosen = next((r for r in rows if int(r['rank']) == rank), None)
    if chosen is None:
        return 'no selection in the plan'
    text = (f'rank {rank} of {len(rows)} by noiseless cost (J = {chosen["cost"]:.2f}) has the '
            f'lowest score = alpha R^ + (1 - alpha) C^ = {alpha:g} x '
            f'{chosen["reward_normalised"]:.3f} + {1.0 - alpha:g} x '
            f'{chosen["covariance_normalised"]:.3f} = {chosen["score"]:.3f}, with R = '
            f'{chosen["reward"]:.2f} (mean final error {chosen["mean_final_error"]:.3f} m + '
            f'mean time to epsilon {chosen["mean_time_to_target"]:.1f} s) and C = '
            f'{chosen["covariance_score"]:.3e} m^4')
    if noiseless_errors is not None:
        excluded = [r + 1 for r, e in enumerate(noiseless_errors) if not e <= near]
        if excluded and len(excluded) < len(rows):
            text += (f'; not eligible (noiseless final error over {near:g} m): rank(s) '
                     f'{", ".join(map(str, excluded))}')
    best = next((r for r in rows if int(r['rank']) == 1), None)
    if best is not None and rank != 1:
        text += (f'; rank 1 scores {best["score"]:.3f} (R^ {best["reward_normalised"]:.3f}, '
                 f'C^ {best["covariance_normalised"]:.3f})')
    return text


def _num(value: Any, spec: str) -> str:
    if isinstance(value, (int, float)) and math.isfinite(value):
        return format(value, spec)
    return 'nan'


def _flag(value: Any) -> str:
    return 'true' if value else 'false'


def result_line(result: dict) -> str:
    """Return the RESULT line (always the last line the demo prints)."""
    selected = result.get('selected')
    return (f'RESULT reached={_flag(result.get("reached"))} '
            f'final_error_m={_num(result.get("final_error_m"), ".3f")} '
            f'detect_s={_num(result.get("detect_s"), ".3f")} '
            f'plan_s={_num(result.get("plan_s"), ".3f")} '
            f'selected={selected if selected is not None else "none"} '
            f'isolated={_flag(result.get("isolated"))} '
            f'faults={",".join(result.get("faults") or ()) or "none"} '
            f'infeasible={_flag(result.get("infeasible"))} '
            f'fallback={result.get("fallback") or "none"} '
            f'max_tilt_deg={_num(result.get("max_tilt_deg"), ".2f")} '
            f'depth_error_m={_num(result.get("depth_error_m"), ".3f")}')


def fault_lines(record: dict, result: dict, names: tuple) -> list:
    """Return the summary's lines on the faults: each one's isolation, and any wrong name."""
    lines = []
    start = record.get('mission_start_s', math.nan)
    for row, spec in zip(result.get('isolations', []), result.get('faults', [])):
        if row['isolated_s'] is None:
            told = 'NOT ISOLATED'
        else:
            told = (f'isolated {_num(row["isolated_s"] - row["injected_s"], ".3f")} s (sim) '
                    f'after it started, first reported {row["reported"]}')
        lines.append(f'  {spec} (sim {_num(row["injected_s"], ".2f")} s, mission '
                     f'{_num(row["injected_s"] - start, ".2f")} s): {told}')
    wrong = wrongly_named(record, names)
    if wrong:
        lines.append(f'  named although no fault was injected on it: {", ".join(wrong)}')
    return lines


def print_summary(record: dict, result: dict, args: argparse.Namespace, names: tuple,
                  analysis=None) -> None:
    """Print the summary of the run: detection, planning, tables, selection, outcome."""
    print('\n== Summary')
    if record.get('failure'):
        print(f'failure: {record["failure"]}')
    faults = result.get('faults') or []
    first = _num(record.get('fault_injected_s'), '.2f')
    told = f'fault {faults[0]} (THRUSTER:KIND[:VALUE]@mission s) at sim {first} s' \
        if len(faults) == 1 else f'{len(faults)} faults {", ".join(faults)} ' \
        f'(THRUSTER:KIND[:VALUE]@mission s), the first at sim {first} s'
    print(f'scenario: start ({START[0]:g}, {START[1]:g}, {START[2]:g}) m NED heading north, '
          f'goal ({record["goal"][0]:g}, {record["goal"][1]:g}) m; {told}, '
          f'{_num(result.get("distance_at_fault_m"), ".2f")} m from the goal; real-time '
          f'factor {args.rtf:g} (measured {_num(record.get("clock_rate"), ".2f")})')
    reports = [(sim, f) for sim, _, f in record.get('faults', [])
               if sim >= record.get('fault_injected_s', math.inf) - 1e-6]
    if result.get('detected', result.get('isolated')):
        print(f'fault detection: {_num(result["detect_s"], ".3f")} s (sim) from the first '
              f'fault to {record.get("detected_faults", "no report")} on thruster_faults' +
              ('; reports: ' + '; '.join(f'{sim:.2f} s {describe_faults(f, names)}'
                                         for sim, f in reports) if len(reports) > 1 else ''))
    else:
        print('fault detection: NOT ISOLATED: the fault monitor never reported the faulty '
              'thrusters on thruster_faults (a thruster the nominal controller hardly commands '
              'gives it no evidence); no recovery was planned and the nominal controller flew '
              f'the mission to its end (sim {_num(result.get("mission_end_s"), ".2f")} s, one '
              'horizon after the last fault)')
    for line in fault_lines(record, result, names):
        print(line)
    if result.get('infeasible'):
        print(f'recovery: INFEASIBLE at sim {_num(result.get("infeasible_s"), ".2f")} s: '
              f'{result.get("infeasible_reason")}')
        print(f'fallback flown: {result.get("fallback")} (the recovery node\'s '
              f'infeasible_action), watched to sim {_num(result.get("mission_end_s"), ".2f")} '
              f's: depth {_num(result.get("depth_at_infeasible_m"), ".2f")} m -> '
              f'{_num(result.get("final_depth_m"), ".2f")} m')
    chosen = recovery_plan(record)
    if chosen is not None:
        plan = chosen[2]
        timings = plan.get('timings', {})
        deadline = record['recovery_parameters']['deadline_s']
        print(f'planning: {plan.get("generations")} DE generations in '
              f'{_num(timings.get("search_s"), ".3f")} s ({plan.get("stop_reason")}; '
              f'deadline_s {deadline:g}) + {_num(timings.get("noisy_s"), ".3f")} s noisy runs '
              f'= {_num(result["plan_s"], ".3f")} s wall; plan received '
              f'{_num(result.get("detect_to_plan_wall_s"), ".2f")} s wall after the detection, '
              f'starting at sim {result["plan_start_s"]:.2f} s '
              f'{result["distance_at_plan_start_m"]:.2f} m from the goal; the predicted start '
              f'was {_num(result.get("start_position_error_m"), ".3f")} m and '
              f'{_num(result.get("start_velocity_error_m_s"), ".3f")} m/s off the odometry')
        print(f'\ncandidates ({len(plan["candidates"])}; R, C and the shares over '
              f'{record["recovery_parameters"]["noise_runs"]} noisy runs at the planner\'s sigma '
              f'{record["recovery_parameters"]["noise_std"]:g}; t_eps: first time within '
              f'epsilon, T if never):')
        print(format_table(plan['candidates'], CANDIDATE_COLUMNS))
        print("\nalpha sweep (the analogue of the paper's Table I):")
        print(alpha_sweep_text(plan))
        errors = analysis.noiseless_errors if analysis is not None else None
        near = float(record['recovery_parameters']['near_m'])
        print(f'\nselected (alpha {plan.get("alpha")}): '
              f'{selection_reason(plan, errors, near)}')
        print(f'predicted (noiseless) final error of the selected plan: '
              f'{_num(result.get("predicted_final_error_m"), ".3f")} m')
        print(portfolio_text(plan, near))
        settings = record['recovery_parameters']
        print(f'replanning (replan_deviation_m {settings.get("replan_deviation_m")}, '
              f'replan_end_error_m {settings.get("replan_end_error_m")}, '
              f'replan_period_s {settings.get("replan_period_s")}): '
              f'{result.get("replans", 0)} replan(s)' +
              (': ' + '; '.join(result['replan_reasons']) if result.get('replan_reasons')
               else '') + f'; {result.get("plans_received", 1)} plan(s) received. The tables '
              'and the comparison are of the first plan, as the paper flies it.')
    if result.get('stopped_episodes'):
        print(f'note: the mock vehicle stopped {result["stopped_episodes"]} time(s) on stale '
              'setpoints (setpoint_timeout_s)')
    flown = 'fallback' if result.get('infeasible') else 'recovery' if \
        result.get('detected', result.get('isolated')) else 'mission (fault not isolated)'
    outcome = 'reached' if result['reached'] else 'NOT reached' + (
        ': the fault set is infeasible, the fallback gave up the goal'
        if result.get('infeasible') else '')
    print(f'final distance to the goal: {_num(result["final_error_m"], ".3f")} m (mean '
          f'odometry over the last {FINAL_WINDOW_S:g} s of the {flown}; tolerance '
          f'{REACH_TOLERANCE_M:g} m): {outcome}')
    print(f'attitude and depth from the first fault to the end (odometry): max tilt '
          f'{_num(result.get("max_tilt_deg"), ".2f")} deg (largest |roll| or |pitch|), max '
          f'depth error {_num(result.get("depth_error_m"), ".3f")} m from the start depth '
          f'{_num(result.get("depth_reference_m"), "g")} m')


def print_comparison(analysis, record: dict | None = None) -> None:
    """Print the comparison table (a)-(e) of a comparison.Analysis, and what it leaves out."""
    if analysis is None or analysis.rows is None:
        return
    runs = len(analysis.paths['de_top1'])
    print(f'\ncomparison over the same {runs} noisy runs (core simulation from the plan start, '
          f"under the mock vehicle's conditions: {analysis.conditions.describe()}; "
          f'{analysis.setup.horizon:g} s; time to target = first time within '
          f'{analysis.near:g} m, T if never) and the recovery as flown (n = 1):')
    print(format_table(analysis.rows, COMPARISON_COLUMNS))
    for note in analysis.notes:
        print(note)
    if math.isfinite(analysis.deviation):
        print(f'(the candidate table recomputed from the plan differs from the one the '
              f'node published by at most {analysis.deviation:.1e})')
    current = planned_current(record) if record is not None else None
    if analysis.deviation > 1e-6 and current is not None and any(current[:2]):
        # A plan computed after the current estimate became trusted (a later fault set).
        print(f'(the node planned in its current estimate ({current[0]:.3f}, {current[1]:.3f}) '
              'm/s N/E, which recovery/plan does not carry: the recomputation takes still '
              'water)')
