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
The demo's figures (matplotlib, Agg): the paper's Figs. 3 to 5, the closed loop, the comparison.

fig3_final_positions.png: the final positions of each candidate's noisy runs with their 95 %
covariance ellipses (the paper's Fig. 3); fig4_paths.png: each candidate's noiseless and noisy
paths (Fig. 4); fig5_commands.png: the selected policy's thruster commands (Fig. 5);
closed_loop.png: the mock vehicle's odometry, its phases and the distance to the goal;
comparison.png: the runs of every method of the comparison, one row per method.
"""

import math
from pathlib import Path
from typing import Sequence

from auv_fault_recovery.demo.comparison import CandidateRuns
import numpy as np

CHI2_95_2DOF = 5.991464547107979
"""Chi-square 95 % quantile with 2 degrees of freedom: the 95 % covariance ellipse."""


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
    fault_detected, plan_start, end: of the recovery or of the mission; missing ones are
    skipped). The time axis shows sim time minus time_offset (the mission start);
    replan_starts: sim times at which a replan took over.
    """
    plt = _pyplot()
    odometry = np.asarray(odometry, dtype=float)
    fig, (ax, ax_d) = plt.subplots(2, 1, figsize=(8.0, 7.0),
                                   gridspec_kw={'height_ratios': [1.0, 1.0]})
    t, x, y = odometry[:, 0], odometry[:, 1], odometry[:, 2]
    fault = events.get('fault_injected', math.inf)
    start = events.get('plan_start', math.inf)
    after_fault = 'fault: coast and hold while planning' if 'fault_detected' in events else \
        'fault not isolated: nominal controller flies on'
    phases = (('nominal controller', t < fault, 'tab:blue'),
              (after_fault, (t >= fault) & (t < start), 'tab:orange'),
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
                         ('plan_start', 'g'), ('end', 'b')):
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
    """Plot the comparison: the paths of each method, one row per method (e: the one run)."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(rows), 1, figsize=(8.0, 1.0 + 1.8 * len(rows)), sharex=True,
                             sharey=True, squeeze=False)
    colours = ('tab:red', 'tab:orange', 'tab:blue', 'tab:green', 'tab:purple', 'tab:brown')
    for i, row in enumerate(rows):
        ax = axes[i][0]
        colour = colours[i % len(colours)]
        runs = paths[row['name']]
        for run in runs:
            ax.plot(run[:, 0], run[:, 1], color=colour, alpha=0.3 if len(runs) > 1 else 0.9,
                    linewidth=0.7)
            ax.plot(run[-1, 0], run[-1, 1], '.', color=colour, markersize=4)
        ax.plot(start[0], start[1], 'ko', markersize=4)
        _circle(ax, target, near, color='0.4', linestyle='--', linewidth=0.8)
        _circle(ax, target, tolerance, color='k', linewidth=0.8)
        ax.plot(target[0], target[1], 'k+', markersize=10)
        ax.text(0.01, 0.92, f'{row["label"]}: final error mean {row["final_error_mean_m"]:.3f}'
                f' m, {row["share_within_near"]:.0%} within {near:g} m',
                transform=ax.transAxes, fontsize=8, va='top')
        _top_view(ax, equal=False, xlabel=i == len(rows) - 1)
    fig.suptitle(f'The same {paths[rows[0]["name"]].shape[0]} noisy runs under the mock '
                 "vehicle's conditions, and the run as flown (lateral axis stretched)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
