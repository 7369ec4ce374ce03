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
The demo's report: noisy re-runs of the plan, the comparison with the baselines, figures, files.

ROS-free: everything here works from the `recovery/plan` JSON, the parameters of the nodes and
the odometry the demo recorded, with the core simulation (core/rollout.py).

Noisy runs of the candidates (Figs. 3 and 4): the plan's start state and candidate parameters,
re-simulated M times with core.rollout.command_noise(setup, M, sigma, seed) at the recovery
node's noise_std and seed, i.e. exactly the runs the node scored (recompute_candidates checks
that its table comes out the same).

Comparison: four ways to fly the same M noisy runs from the plan's start state (the state the
planning model predicts for the moment the plan starts), over the plan's horizon T at its step
dt, with the same M noise sequences, drawn like the node's but at the mock vehicle's command
noise sigma (the noise of the vehicle actually flown):
  (a) no recovery: NominalController with every thruster assumed usable, while the failed one
      gives no thrust (the nominal controller keeps commanding it);
  (b) re-allocation: NominalController.for_faults, the failed thruster's column removed from the
      allocation (pseudo-inverse over the remaining thrusters), same guidance and gains;
  (c) the top-1 DE policy by noiseless cost (candidate rank 1);
  (d) the covariance-selected policy (the rank the node selected).
(a) and (b) are closed-loop (10 Hz at dt = 0.1 s, on the true state: no sensor noise); (c) and
(d) are open-loop time-dependent policies with the depth hold, as the recovery node flies them.
Metrics per method over the M runs: final distance to the target at T (mean, 95th percentile
with linear interpolation), the share of runs ending within epsilon and within the near radius
(0.2 m), and the time to target: the first time within the near radius, a run that never gets
there counting T (as eq. 5 counts the horizon for the epsilon radius).
"""

from concurrent.futures import ProcessPoolExecutor
import csv
from dataclasses import dataclass
import json
import math
import multiprocessing
from pathlib import Path
from typing import Any, Sequence

from auv_fault_recovery.core.faults import FaultState
from auv_fault_recovery.core.nominal_control import NominalController
from auv_fault_recovery.core.robustness import COVARIANCE_METRICS, score_candidates
from auv_fault_recovery.core.rollout import batched_rollout, command_noise, RolloutSetup, \
    simulate_step
from auv_fault_recovery.core.vehicle import VehicleConfig
import numpy as np

METHODS = (
    ('a', 'no_recovery', '(a) no recovery (nominal controller, all thrusters)'),
    ('b', 'reallocation', '(b) re-allocation (failed column removed)'),
    ('c', 'de_top1', '(c) DE top-1 by noiseless cost'),
    ('d', 'covariance_selected', '(d) covariance-selected policy'),
)
CHI2_95_2DOF = 5.991464547107979
"""Chi-square 95 % quantile with 2 degrees of freedom: the 95 % covariance ellipse."""


@dataclass(frozen=True)
class CandidateRuns:
    """Noiseless and noisy runs of the plan's candidates, candidates in noiseless rank order."""

    noiseless_paths: np.ndarray      # (n, K + 1, 2)
    noisy_paths: np.ndarray          # (n, M, K + 1, 2)
    final_positions: np.ndarray      # (n, M, 2)
    time_to_target: np.ndarray       # (n, M), inf where never within epsilon
    table: Any                       # core.robustness.RobustnessTable of the recomputation


def plan_setup(plan: dict, vehicle: VehicleConfig, faults: FaultState,
               velocity_weight: float, tolerance: float) -> RolloutSetup:
    """Return the RolloutSetup a `recovery/plan` message was computed for."""
    for key in ('start_state', 'target', 'horizon_s', 'dt_s', 'fourier_order', 'driven'):
        if key not in plan:
            raise ValueError(f'the plan has no {key!r}')
    return RolloutSetup(vehicle, faults, tuple(plan['start_state']), tuple(plan['target']),
                        horizon=float(plan['horizon_s']), dt=float(plan['dt_s']),
                        velocity_weight=float(velocity_weight), tolerance=float(tolerance),
                        basis_order=int(plan['fourier_order']),
                        driven=tuple(int(j) for j in plan['driven']),
                        basis_horizon=plan.get('basis_horizon_s'),
                        basis_offset=float(plan.get('basis_offset_s', 0.0)))


def plan_thetas(plan: dict, setup: RolloutSetup) -> np.ndarray:
    """Return the candidates' parameters (n, P) of a plan, in noiseless rank order."""
    thetas = np.asarray(plan.get('candidate_thetas', []), dtype=float)
    if thetas.ndim != 2 or thetas.shape[0] < 1 or thetas.shape[1] != setup.parameter_count:
        raise ValueError(f'candidate_thetas must be (n, {setup.parameter_count}), got '
                         f'{thetas.shape}')
    return thetas


def recompute_candidates(setup: RolloutSetup, thetas: np.ndarray, runs: int, sigma: float,
                         seed: int, alpha: float, metric: str = 'product',
                         near: float = 0.2) -> CandidateRuns:
    """
    Re-run every candidate noiseless and M times noisy, as the planner does; score them.

    As in core.planner.plan_recovery: the same noise sequences for every candidate, and only
    candidates whose noiseless run ends within `near` may be selected (all when none does).
    """
    if metric not in COVARIANCE_METRICS:
        raise ValueError(f'covariance metric must be one of {COVARIANCE_METRICS}')
    n = thetas.shape[0]
    clean = batched_rollout(setup, thetas, record=True)
    noise = command_noise(setup, runs, sigma, seed)
    noisy = batched_rollout(setup, np.repeat(thetas, runs, axis=0),
                            np.tile(noise, (n, 1, 1)), record=True)
    finals = noisy.final_state[:, :2].reshape(n, runs, 2)
    times = noisy.time_to_target.reshape(n, runs)
    target = np.array(setup.target)
    eligible = np.linalg.norm(clean.final_state[:, :2] - target, axis=1) <= near
    table = score_candidates(finals, times, target, setup.horizon, setup.tolerance, alpha,
                             costs=clean.cost, metric=metric, near=near, eligible=eligible)
    return CandidateRuns(noiseless_paths=clean.states[:, :, :2],
                         noisy_paths=noisy.states[:, :, :2].reshape(n, runs, -1, 2),
                         final_positions=finals, time_to_target=times, table=table)


def table_deviation(plan_rows: Sequence[dict], table: Any) -> float:
    """Return the largest difference between the plan's and a recomputed candidate table."""
    columns = ('mean_final_error', 'share_within_tolerance', 'share_within_near',
               'mean_time_to_target', 'score')
    recomputed = [c.as_row() for c in table.candidates]
    if len(recomputed) != len(plan_rows):
        return math.inf
    return max((abs(float(a[k]) - float(b[k])) for a, b in zip(plan_rows, recomputed)
                for k in columns), default=0.0)


def _nominal_paths(vehicle: VehicleConfig, faults: FaultState, start: np.ndarray,
                   goal: np.ndarray, noise: np.ndarray, dt: float,
                   usable_faults: FaultState | None) -> np.ndarray:
    """Fly the nominal controller through each noise sequence; return (M, K + 1, 2) paths."""
    if usable_faults is None:
        controller = NominalController(vehicle)
    else:
        controller = NominalController.for_faults(vehicle, usable_faults)
    runs, steps, _ = noise.shape
    paths = np.empty((runs, steps + 1, 2))
    for m in range(runs):
        controller.reset()
        state = np.array(start, dtype=float)
        paths[m, 0] = state[:2]
        for k in range(steps):
            state = simulate_step(vehicle, faults, state,
                                  controller.command(state, goal) + noise[m, k], dt)
            paths[m, k + 1] = state[:2]
    return paths


def nominal_paths(setup: RolloutSetup, goal_z: float, noise: np.ndarray, reallocate: bool,
                  jobs: int = 1) -> np.ndarray:
    """
    Return the (M, K + 1, 2) paths of the nominal controller through M noise sequences.

    reallocate: False is baseline (a), every thruster in the allocation; True is (b), the
    allocation over the thrusters the faults leave controllable. The physics always has the
    setup's faults. jobs > 1 splits the runs over spawned processes (the loop is pure Python).
    """
    start = np.array(setup.start)
    goal = np.array([setup.target[0], setup.target[1], float(goal_z)])
    usable = setup.faults if reallocate else None
    args = (setup.vehicle, setup.faults, start, goal)
    jobs = max(1, min(int(jobs), noise.shape[0]))
    if jobs == 1:
        return _nominal_paths(*args, noise, setup.dt, usable)
    chunks = np.array_split(noise, jobs)
    context = multiprocessing.get_context('spawn')   # never fork a process running DDS
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context) as pool:
        futures = [pool.submit(_nominal_paths, *args, chunk, setup.dt, usable)
                   for chunk in chunks]
        return np.concatenate([f.result() for f in futures])


def policy_paths(setup: RolloutSetup, theta: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """Return the (M, K + 1, 2) paths of one policy through M noise sequences."""
    runs = noise.shape[0]
    result = batched_rollout(setup, np.repeat(np.asarray(theta)[None, :], runs, axis=0),
                             noise, record=True)
    return result.states[:, :, :2]


def outcome_metrics(paths: np.ndarray, target: Sequence[float], tolerance: float,
                    near: float, dt: float) -> dict:
    """
    Return the comparison metrics of M runs, paths (M, K + 1, 2) sampled every dt.

    final error at the last sample; time to target = first sample within `near`, T (the last
    sample's time) for a run that never gets there.
    """
    paths = np.asarray(paths, dtype=float)
    if paths.ndim != 3 or paths.shape[2] != 2 or paths.shape[1] < 2:
        raise ValueError(f'paths must be (M, K + 1, 2), got {paths.shape}')
    distance = np.linalg.norm(paths - np.asarray(target, dtype=float), axis=2)
    final = distance[:, -1]
    horizon = (paths.shape[1] - 1) * dt
    within = distance <= near
    arrived = within.any(axis=1)
    first = np.where(arrived, within.argmax(axis=1) * dt, horizon)
    return {
        'runs': int(paths.shape[0]),
        'final_error_mean_m': float(final.mean()),
        'final_error_p95_m': float(np.percentile(final, 95)),
        'final_error_max_m': float(final.max()),
        'share_within_tolerance': float(np.mean(final <= tolerance)),
        'share_within_near': float(np.mean(final <= near)),
        'share_ever_near': float(np.mean(arrived)),
        'time_to_near_mean_s': float(first.mean()),
    }


def compare(setup: RolloutSetup, thetas: np.ndarray, selected_rank: int, goal_z: float,
            runs: int, sigma: float, seed: int, near: float, jobs: int = 1) -> tuple:
    """
    Return (rows, paths) of the comparison (a)-(d); see the module docstring.

    rows: one dict per method (key, name, label, the outcome_metrics); paths: name -> (M, K + 1,
    2). The noise: command_noise(setup, runs, sigma, seed), the same for all four.
    """
    if not (1 <= selected_rank <= thetas.shape[0]):
        raise ValueError(f'selected rank {selected_rank} is not in 1..{thetas.shape[0]}')
    noise = command_noise(setup, runs, sigma, seed)
    paths = {
        'no_recovery': nominal_paths(setup, goal_z, noise, reallocate=False, jobs=jobs),
        'reallocation': nominal_paths(setup, goal_z, noise, reallocate=True, jobs=jobs),
        'de_top1': policy_paths(setup, thetas[0], noise),
        'covariance_selected': policy_paths(setup, thetas[selected_rank - 1], noise),
    }
    rows = []
    for key, name, label in METHODS:
        row = {'key': key, 'name': name, 'label': label}
        if name == 'de_top1':
            row['rank'] = 1
        elif name == 'covariance_selected':
            row['rank'] = int(selected_rank)
        row.update(outcome_metrics(paths[name], setup.target, setup.tolerance, near, setup.dt))
        rows.append(row)
    return rows, paths


# Tables -----------------------------------------------------------------------------------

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
    ('method', 'label', ''), ('err mean m', 'final_error_mean_m', '.3f'),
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


def write_csv(path: Path, rows: Sequence[dict], keys: Sequence[str] | None = None) -> None:
    """Write rows (dicts) to a CSV file; keys default to the first row's."""
    rows = list(rows)
    keys = list(keys if keys is not None else (rows[0].keys() if rows else []))
    with open(path, 'w', newline='') as handle:
        writer = csv.DictWriter(handle, fieldnames=keys, extrasaction='ignore')
        writer.writeheader()
        for row in rows:
            writer.writerow(row)


def to_jsonable(value: Any) -> Any:
    """Return value with numpy types, tuples and non-finite floats made JSON-friendly."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        number = float(value)
        return number if math.isfinite(number) else None
    return value


# Figures ----------------------------------------------------------------------------------

def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _colours(count: int) -> list:
    plt = _pyplot()
    cmap = plt.get_cmap('tab10')
    return [cmap(i % 10) for i in range(count)]


def _circle(ax, centre: Sequence[float], radius: float, **style) -> None:
    """Draw a circle around a world (x north, y east) point on a top-view axes."""
    angle = np.linspace(0.0, 2.0 * math.pi, 181)
    ax.plot(centre[0] + radius * np.cos(angle), centre[1] + radius * np.sin(angle), **style)


def _top_view(ax, equal: bool = True, xlabel: bool = True, ylabel: bool = True) -> None:
    """Label a top view: north x to the right, east y downwards (NED seen from above)."""
    if xlabel:
        ax.set_xlabel('north x [m]')
    if ylabel:
        ax.set_ylabel('east y [m]')
    if not ax.yaxis_inverted():
        ax.invert_yaxis()
    if equal:
        ax.set_aspect('equal', adjustable='datalim')
    ax.grid(True, alpha=0.3)


def covariance_ellipse(mean: np.ndarray, covariance: np.ndarray,
                       quantile: float = CHI2_95_2DOF, points: int = 121) -> np.ndarray:
    """Return (points, 2) on the ellipse (x - mean)^T Q^-1 (x - mean) = quantile."""
    values, vectors = np.linalg.eigh(np.asarray(covariance, dtype=float))
    values = np.clip(values, 0.0, None)
    angle = np.linspace(0.0, 2.0 * math.pi, points)
    unit = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    return np.asarray(mean) + (unit * np.sqrt(quantile * values)) @ vectors.T


def figure_final_positions(path: Path, runs: CandidateRuns, target: Sequence[float],
                           selected_rank: int, tolerance: float, near: float,
                           sigma: float) -> None:
    """Fig. 3: the final positions of each candidate's noisy runs, circles and ellipses."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    colours = _colours(runs.final_positions.shape[0])
    target = np.asarray(target, dtype=float)
    _circle(ax, target, near, color='0.5', linestyle='--', linewidth=1.0, label=f'{near:g} m')
    _circle(ax, target, tolerance, color='k', linewidth=1.2, label=f'epsilon = {tolerance:g} m')
    for p, finals in enumerate(runs.final_positions):
        rank = p + 1
        chosen = rank == selected_rank
        label = f'policy {rank}' + (' (selected)' if chosen else '')
        ax.scatter(finals[:, 0], finals[:, 1], s=34 if chosen else 14, color=colours[p],
                   marker='*' if chosen else 'o', alpha=0.8, label=label, zorder=3)
        if finals.shape[0] >= 3:
            ellipse = covariance_ellipse(finals.mean(axis=0), np.cov(finals.T, ddof=1))
            ax.plot(ellipse[:, 0], ellipse[:, 1], color=colours[p],
                    linewidth=2.0 if chosen else 1.0)
    ax.plot(target[0], target[1], 'k+', markersize=12, label='target')
    _top_view(ax)
    ax.set_title(f'Final positions of {runs.final_positions.shape[1]} noisy runs per policy\n'
                 f'(command noise sigma {sigma:g}; 95 % covariance ellipses)', fontsize=10)
    ax.legend(fontsize=8, loc='best')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_paths(path: Path, runs: CandidateRuns, start: Sequence[float],
                 target: Sequence[float], selected_rank: int, tolerance: float,
                 near: float) -> None:
    """Fig. 4: each candidate's noiseless path and its noisy paths, one row per candidate."""
    plt = _pyplot()
    n = runs.noiseless_paths.shape[0]
    fig, axes = plt.subplots(n, 1, figsize=(8.0, 1.2 + 1.7 * n), squeeze=False, sharex=True,
                             sharey=True)
    colours = _colours(n)
    for p in range(n):
        ax = axes[p][0]
        for noisy in runs.noisy_paths[p]:
            ax.plot(noisy[:, 0], noisy[:, 1], color=colours[p], alpha=0.25, linewidth=0.7)
        clean = runs.noiseless_paths[p]
        ax.plot(clean[:, 0], clean[:, 1], color='k', linewidth=1.6, label='noiseless')
        ax.plot(start[0], start[1], 'ko', markersize=4, label='plan start')
        _circle(ax, target, near, color='0.4', linestyle='--', linewidth=0.8)
        _circle(ax, target, tolerance, color='r', linewidth=1.0)
        ax.plot(target[0], target[1], 'r+', markersize=10)
        chosen = p + 1 == selected_rank
        ax.text(0.01, 0.92, f'policy {p + 1}' + (' (selected)' if chosen else ''),
                transform=ax.transAxes, fontsize=9, va='top',
                fontweight='bold' if chosen else 'normal')
        _top_view(ax, equal=False, xlabel=p == n - 1)
    axes[0][0].legend(fontsize=7, loc='upper center', ncol=2)
    fig.suptitle('Noiseless (black) and noisy paths of the top policies '
                 '(lateral axis stretched)', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def figure_commands(path: Path, setpoints: np.ndarray, dt: float, names: Sequence[str],
                    driven: Sequence[int], command_min: Sequence[float],
                    command_max: Sequence[float]) -> None:
    """Fig. 5: the selected policy's commands of the driven thrusters, with their limits."""
    plt = _pyplot()
    setpoints = np.asarray(setpoints, dtype=float)
    times = np.arange(setpoints.shape[0]) * dt
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    colours = _colours(len(names))
    for j in driven:
        ax.plot(times, setpoints[:, j], color=colours[j], linewidth=1.6, label=names[j])
        for limit in (command_min[j], command_max[j]):
            ax.axhline(limit, color=colours[j], linestyle=':', linewidth=1.0)
    for j in range(len(names)):
        if j not in driven and np.any(setpoints[:, j]):
            ax.plot(times, setpoints[:, j], color=colours[j], linewidth=0.8, alpha=0.7,
                    linestyle='--', label=f'{names[j]} (depth hold)')
    ax.set_xlabel('plan time t [s]')
    ax.set_ylabel('normalised command')
    ax.set_title('Selected policy: thruster commands (dotted: saturation limits)', fontsize=10)
    ax.legend(fontsize=8, loc='best', ncol=2)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_closed_loop(path: Path, odometry: np.ndarray, events: dict, goal: Sequence[float],
                       predicted: np.ndarray | None, near: float, tolerance: float,
                       time_offset: float = 0.0, replan_starts: Sequence[float] = ()) -> None:
    """
    Plot the mock vehicle's recorded trajectory (nominal, fault, hold, recovery) and the plan.

    odometry: (N, 3) rows (sim time s, x, y). events: name -> sim time (fault_injected,
    fault_detected, plan_start, done; missing ones are skipped). The time axis shows sim time
    minus time_offset (the mission start); replan_starts: sim times at which a replan took over.
    """
    plt = _pyplot()
    odometry = np.asarray(odometry, dtype=float)
    fig, (ax, ax_d) = plt.subplots(2, 1, figsize=(8.0, 7.0),
                                   gridspec_kw={'height_ratios': [1.0, 1.0]})
    t, x, y = odometry[:, 0], odometry[:, 1], odometry[:, 2]
    fault = events.get('fault_injected', math.inf)
    start = events.get('plan_start', math.inf)
    phases = (('nominal controller', t < fault, 'tab:blue'),
              ('fault: coast and hold while planning', (t >= fault) & (t < start),
               'tab:orange'),
              ('recovery policy', t >= start, 'tab:green'))
    for label, mask, colour in phases:
        if np.any(mask):
            ax.plot(x[mask], y[mask], color=colour, linewidth=1.6, label=label)
    if predicted is not None and len(predicted):
        predicted = np.asarray(predicted, dtype=float)
        ax.plot(predicted[:, 0], predicted[:, 1], 'k--', linewidth=1.0,
                label='predicted by the last plan')
    for name, marker in (('fault_injected', 'rx'), ('fault_detected', 'm^'),
                         ('plan_start', 'gs')):
        when = events.get(name)
        if when is not None and math.isfinite(when) and len(t):
            k = int(np.clip(np.searchsorted(t, when), 0, len(t) - 1))
            ax.plot(x[k], y[k], marker, markersize=8, label=name.replace('_', ' '))
    _circle(ax, goal, near, color='0.4', linestyle='--', linewidth=0.8, label=f'{near:g} m')
    ax.plot(goal[0], goal[1], 'r+', markersize=12, label='goal')
    _top_view(ax)
    ax.legend(fontsize=7, loc='best', ncol=2)
    ax.set_title('Closed loop on the mock vehicle (odometry, top view)', fontsize=10)

    distance = np.hypot(x - goal[0], y - goal[1])
    ax_d.semilogy(t - time_offset, np.maximum(distance, 1e-3), color='k', linewidth=1.0)
    ax_d.axhline(near, color='0.4', linestyle='--', linewidth=0.8, label=f'{near:g} m')
    ax_d.axhline(tolerance, color='r', linestyle=':', linewidth=0.8,
                 label=f'epsilon {tolerance:g} m')
    for name, colour in (('fault_injected', 'r'), ('fault_detected', 'm'),
                         ('plan_start', 'g'), ('done', 'b')):
        when = events.get(name)
        if when is not None and math.isfinite(when):
            ax_d.axvline(when - time_offset, color=colour, linewidth=0.8,
                         label=name.replace('_', ' '))
    for index, when in enumerate(replan_starts):
        ax_d.axvline(when - time_offset, color='0.5', linestyle=':', linewidth=0.9,
                     label='replan takes over' if index == 0 else None)
    ax_d.set_xlabel('mission time [s] (sim time since the goal was sent)')
    ax_d.set_ylabel('distance to goal [m]')
    ax_d.grid(True, which='both', alpha=0.3)
    ax_d.legend(fontsize=7, loc='best', ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def figure_comparison(path: Path, rows: Sequence[dict], paths: dict, start: Sequence[float],
                      target: Sequence[float], near: float, tolerance: float) -> None:
    """Plot the comparison: the M paths of each method (a)-(d), one row per method."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(rows), 1, figsize=(8.0, 1.0 + 1.8 * len(rows)), sharex=True,
                             sharey=True, squeeze=False)
    colours = ('tab:red', 'tab:orange', 'tab:blue', 'tab:green')
    for i, row in enumerate(rows):
        ax = axes[i][0]
        colour = colours[i % len(colours)]
        for run in paths[row['name']]:
            ax.plot(run[:, 0], run[:, 1], color=colour, alpha=0.3, linewidth=0.7)
            ax.plot(run[-1, 0], run[-1, 1], '.', color=colour, markersize=4)
        ax.plot(start[0], start[1], 'ko', markersize=4)
        _circle(ax, target, near, color='0.4', linestyle='--', linewidth=0.8)
        _circle(ax, target, tolerance, color='k', linewidth=0.8)
        ax.plot(target[0], target[1], 'k+', markersize=10)
        ax.text(0.01, 0.92, f'{row["label"]}: final error mean {row["final_error_mean_m"]:.3f}'
                f' m, {row["share_within_near"]:.0%} within {near:g} m',
                transform=ax.transAxes, fontsize=8, va='top')
        _top_view(ax, equal=False, xlabel=i == len(rows) - 1)
    fig.suptitle(f'The same {paths[rows[0]["name"]].shape[0]} noisy runs, four ways to fly '
                 'them (lateral axis stretched)', fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# The report -------------------------------------------------------------------------------

def recovery_plan(record: dict) -> tuple | None:
    """
    Return (sim s, wall s, plan) of the plan that answered the last fault set, or None.

    That is the first `recovery/plan` message after the last change of `thruster_faults`: the
    node republishes the plan on every replan (replan_period_s), and the report is about the
    plan computed when the fault was detected.
    """
    changes = []
    for _, wall, faults in record.get('faults', []):
        if not changes or faults != changes[-1][1]:
            changes.append((wall, faults))
    since = changes[-1][0] if changes else -math.inf
    plans = [entry for entry in record.get('plans', []) if entry[1] >= since]
    return plans[0] if plans else None


@dataclass
class Analysis:
    """What the report computes from a run: the plan's problem, re-runs and the comparison."""

    plan: dict
    setup: RolloutSetup
    thetas: np.ndarray
    near: float
    noiseless_errors: np.ndarray            # (n,) final distance of each candidate, noiseless
    runs: CandidateRuns | None = None       # the node's noisy runs, recomputed
    deviation: float = math.nan             # largest difference to the node's table
    rows: list | None = None                # comparison (a)-(d)
    paths: dict | None = None
    comparison_noise_std: float = math.nan
    seed: int = 0


def analyse_plan(record: dict, jobs: int = 1, comparison: bool = True) -> Analysis | None:
    """
    Rebuild the plan's problem and (comparison) re-run the candidates and the baselines.

    None when the run produced no plan. Needs record['recovery_parameters'] (the node's
    parameters as read from its parameter service) and, for the comparison,
    record['mock_parameters'].
    """
    from auv_fault_recovery.core.vehicle import default_vehicle_config_path, \
        load_vehicle_config

    chosen = recovery_plan(record)
    if chosen is None:
        return None
    _, wall, plan = chosen
    recovery = record['recovery_parameters']
    vehicle = load_vehicle_config(recovery.get('vehicle_config') or
                                  str(default_vehicle_config_path()))
    reports = [f for _, when, f in record.get('faults', []) if when <= wall and not f.is_healthy]
    if not reports:
        raise ValueError('no fault report preceded the plan')
    setup = plan_setup(plan, vehicle, reports[-1], recovery['velocity_weight'],
                       recovery['tolerance_m'])
    thetas = plan_thetas(plan, setup)
    clean = batched_rollout(setup, thetas)
    errors = np.linalg.norm(clean.final_state[:, :2] - np.array(setup.target), axis=1)
    near = float(recovery['near_m'])
    analysis = Analysis(plan=plan, setup=setup, thetas=thetas, near=near,
                        noiseless_errors=errors, seed=int(recovery['seed']))
    if not comparison:
        return analysis
    analysis.runs = recompute_candidates(
        setup, thetas, int(recovery['noise_runs']), float(recovery['noise_std']),
        int(recovery['seed']), float(plan['alpha']), recovery['covariance_metric'], near)
    analysis.deviation = table_deviation(plan['candidates'], analysis.runs.table)
    analysis.comparison_noise_std = float(record['mock_parameters']['command_noise_std'])
    analysis.rows, analysis.paths = compare(
        setup, thetas, int(plan['selected_rank']), float(record['goal'][2]),
        int(recovery['noise_runs']), analysis.comparison_noise_std, analysis.seed, near,
        jobs=jobs)
    return analysis


def _event_times(record: dict, result: dict) -> dict:
    events = {'fault_injected': record.get('fault_injected_s'),
              'fault_detected': record.get('fault_detected_s'),
              'plan_start': result.get('plan_start_s'), 'done': result.get('plan_end_s')}
    return {k: float(v) for k, v in events.items() if v is not None and math.isfinite(v)}


def _replan_starts(record: dict) -> list:
    """Return the sim times at which the plans after the recovery plan took over."""
    chosen = recovery_plan(record)
    if chosen is None:
        return []
    later = [plan for _, wall, plan in record.get('plans', []) if wall > chosen[1]]
    return [float(plan['start_time_s']) for plan in later if 'start_time_s' in plan]


def _transitions(statuses: Sequence) -> list:
    """Return the status changes: [{'sim_s', 'state', 'reason'}] without the repeats."""
    changes = []
    for sim, _, status in statuses:
        state = status.get('state')
        if not changes or changes[-1]['state'] != state:
            changes.append({'sim_s': sim, 'state': state, 'reason': status.get('reason')})
    return changes


def write_report(output: Path, record: dict, result: dict, options: dict,
                 analysis: Analysis | None, figures: bool = True) -> list:
    """
    Write results.json, plan.json, the CSV files and (figures) the figures; return the names.

    results.json holds the options, the scenario, every node's parameters, the seeds, the run's
    events and result, the plan (without its setpoints), the recomputation check and the
    comparison; comparison.csv the comparison rows, candidates.csv the node's table,
    trajectory.csv the recorded odometry (sim s, x, y).
    """
    output = Path(output)
    output.mkdir(parents=True, exist_ok=True)
    files: list = []
    recovery = record.get('recovery_parameters', {})
    mock = record.get('mock_parameters', {})
    odometry = np.array([row[:3] for row in record.get('odometry', [])], dtype=float)
    results: dict = {
        'options': {k: (str(v) if isinstance(v, Path) else v) for k, v in options.items()},
        'scenario': {'start': record.get('start'), 'goal': record.get('goal'),
                     'mission_start_s': record.get('mission_start_s'),
                     'fault_injected_s': record.get('fault_injected_s'),
                     'fault_request': record.get('fault_request'),
                     'ros_domain_id': record.get('ros_domain_id'),
                     'node_arguments': record.get('node_arguments')},
        'recovery_parameters': recovery, 'mock_parameters': mock,
        'monitor_parameters': record.get('monitor_parameters', {}),
        'seeds': {'recovery_node': recovery.get('seed'), 'mock_vehicle_node': mock.get('seed'),
                  'noisy_runs_and_comparison': recovery.get('seed')},
        'failure': record.get('failure'), 'exit_codes': record.get('exit_codes'),
        'timing': {k: record.get(k) for k in ('startup_wall_s', 'run_wall_s', 'clock_rate')},
        'fault_reports': [{'sim_s': sim, 'faults': [f.kind(i) for i in range(f.thruster_count)],
                           'efficiency': list(f.efficiency)}
                          for sim, _, f in record.get('faults', [])],
        'control_modes': [{'sim_s': sim, 'mode': mode} for sim, mode in record.get('modes', [])],
        'status_transitions': _transitions(record.get('statuses', [])),
        'plans_received': len(record.get('plans', [])),
        'result': result,
    }
    if len(odometry):
        write_csv(output / 'trajectory.csv',
                  [{'sim_s': t, 'x_m': x, 'y_m': y} for t, x, y in odometry])
        files.append('trajectory.csv')
    if analysis is not None:
        plan = analysis.plan
        results['plan'] = {k: v for k, v in plan.items() if k != 'setpoints'}
        results['noiseless_final_error_m'] = analysis.noiseless_errors
        with open(output / 'plan.json', 'w') as handle:
            json.dump(to_jsonable(plan), handle)
        write_csv(output / 'candidates.csv', plan.get('candidates', []))
        files += ['plan.json', 'candidates.csv']
    if analysis is not None and analysis.runs is not None:
        results['recomputed_candidates'] = {
            'max_deviation_from_plan_table': analysis.deviation,
            'selected_rank': analysis.runs.table.selected_candidate.rank,
            'rows': [c.as_row() for c in analysis.runs.table.candidates]}
    if analysis is not None and analysis.rows is not None:
        setup = analysis.setup
        results['comparison'] = {
            'rows': analysis.rows, 'runs': int(recovery['noise_runs']),
            'noise_std': analysis.comparison_noise_std, 'noise_seed': analysis.seed,
            'noise': 'core.rollout.command_noise(setup, runs, noise_std, noise_seed): the same '
                     "sequences for all four methods, at the mock vehicle's command_noise_std",
            'start': 'the plan start state (recovery/plan start_state), time 0 = plan start',
            'horizon_s': setup.horizon, 'dt_s': setup.dt, 'tolerance_m': setup.tolerance,
            'near_m': analysis.near,
            'time_to_near': 'first time within near_m of the target; T if never',
            'final_error_p95': 'numpy.percentile(..., 95), linear interpolation',
            'markdown': markdown_table(analysis.rows, COMPARISON_COLUMNS)}
        write_csv(output / 'comparison.csv', analysis.rows)
        files.append('comparison.csv')
    events = _event_times(record, result)
    if figures and analysis is not None and analysis.runs is not None:
        setup, runs, plan = analysis.setup, analysis.runs, analysis.plan
        vehicle = setup.vehicle
        selected = int(plan['selected_rank'])
        figure_final_positions(output / 'fig3_final_positions.png', runs, setup.target,
                               selected, setup.tolerance, analysis.near,
                               float(recovery['noise_std']))
        figure_paths(output / 'fig4_paths.png', runs, setup.start, setup.target, selected,
                     setup.tolerance, analysis.near)
        figure_commands(output / 'fig5_commands.png', np.array(plan['setpoints']), setup.dt,
                        vehicle.thruster_names, setup.driven, vehicle.command_min,
                        vehicle.command_max)
        files += ['fig3_final_positions.png', 'fig4_paths.png', 'fig5_commands.png']
        if analysis.rows is not None:
            figure_comparison(output / 'comparison.png', analysis.rows, analysis.paths,
                              setup.start, setup.target, analysis.near, setup.tolerance)
            files.append('comparison.png')
    if figures and len(odometry):
        predicted = None
        if record.get('path'):
            predicted = np.array(record['path'])
        elif analysis is not None and analysis.runs is not None:
            predicted = analysis.runs.noiseless_paths[int(analysis.plan['selected_rank']) - 1]
        offset = record.get('mission_start_s')
        figure_closed_loop(output / 'closed_loop.png', odometry, events, record['goal'],
                           predicted, float(recovery.get('near_m', 0.2)),
                           float(recovery.get('tolerance_m', 0.02)),
                           float(offset) if offset is not None else 0.0,
                           replan_starts=_replan_starts(record))
        files.append('closed_loop.png')
    with open(output / 'results.json', 'w') as handle:
        json.dump(to_jsonable(results), handle, indent=1)
    return ['results.json'] + files
