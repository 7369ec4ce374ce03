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
The demo's measurements of its run: detection, planning, the outcome, the recovery as flown.

Success: the final distance to the goal (mean odometry position over the last FINAL_WINDOW_S =
0.5 s sim before the end) within REACH_TOLERANCE_M = 0.2 m, the predecessors' success radius,
with no failure of the run. The end is the recovery's (the first `done` after the recovery plan,
at least the plan's horizon) when the fault was isolated and a plan flown, with status `done`;
when the fault was not isolated, the mission's (mission.py: one horizon after the fault, flown
by the nominal controller), and the result says isolated = false.
"""

import math
from typing import Any, Sequence

import numpy as np

REACH_TOLERANCE_M = 0.2                 # success radius [ICRA14, shared/REFERENCE.md]
FINAL_WINDOW_S = 0.5                    # sim s of odometry averaged for the final error


def final_error(odometry: Sequence, end_s: float, goal: Sequence[float]) -> float:
    """Return the distance of the mean position over the FINAL_WINDOW_S before end_s to goal."""
    window = [row[1:3] for row in odometry if end_s - FINAL_WINDOW_S <= row[0] <= end_s]
    if not window:
        window = [row[1:3] for row in odometry[-5:]]
    if not window:
        return math.nan
    mean = [sum(v) / len(window) for v in zip(*window)]
    return math.hypot(mean[0] - goal[0], mean[1] - goal[1])


def recovery_plan(record: dict) -> tuple | None:
    """
    Return (sim s, wall s, plan) of the plan that answered the last fault set, or None.

    That is the first `recovery/plan` message after the last change of `thruster_faults`' kinds:
    the node republishes the plan on every replan (replan_period_s), and the report is about the
    plan computed when the fault was detected. A new value of the same kinds (the monitor
    republishes a stuck command as its estimate settles) is a refinement, not a new fault set:
    the node checks the running plan against it, and may plan no more.
    """
    changes = []
    for _, wall, faults in record.get('faults', []):
        kinds = tuple(faults.kind(i) for i in range(faults.thruster_count))
        if not changes or kinds != changes[-1][1]:
            changes.append((wall, kinds))
    since = changes[-1][0] if changes else -math.inf
    plans = [entry for entry in record.get('plans', []) if entry[1] >= since]
    return plans[0] if plans else None


def analyse_run(record: dict) -> dict:
    """Return the run's measurements: detection, planning, final error, success."""
    goal = record['goal']
    result: dict[str, Any] = {'reached': False, 'isolated': 'fault_detected_s' in record,
                              'final_error_m': math.nan, 'detect_s': math.nan,
                              'plan_s': math.nan, 'selected': None}
    if result['isolated']:
        result['detect_s'] = record['fault_detected_s'] - record['fault_injected_s']
    statuses = [s for _, _, s in record.get('statuses', [])]
    final_status = statuses[-1] if statuses else {}
    result['final_state'] = final_status.get('state')
    result['final_reason'] = final_status.get('reason')
    odometry = record.get('odometry', [])
    chosen = recovery_plan(record)
    if chosen is not None:
        sim, wall, plan = chosen
        result['plans_received'] = len(record.get('plans', []))
        result['plan_s'] = float(plan.get('timings', {}).get('total_s', math.nan))
        result['selected'] = int(plan['selected_rank'])
        result['plan_start_s'] = float(plan['start_time_s'])
        result['plan_received_s'] = sim
        if 'fault_detected_wall' in record:
            result['detect_to_plan_wall_s'] = wall - record['fault_detected_wall']
        end_s = result['plan_start_s'] + float(plan['horizon_s'])
        # Replans (replan_deviation_m, replan_period_s) may extend the mission: its end is
        # the first 'done' after the plan.
        done = [s.get('time_s', sim_s) for sim_s, _, s in record.get('statuses', [])
                if s.get('state') == 'done' and sim_s >= sim]
        if done and isinstance(done[0], (int, float)):
            end_s = max(end_s, float(done[0]))
        result['plan_end_s'] = end_s
        result['final_error_m'] = final_error(odometry, end_s, goal)
        start = plan['start_state']
        result['distance_at_plan_start_m'] = math.hypot(start[0] - goal[0], start[1] - goal[1])
        # How well the node predicted its start: odometry around the start against the plan.
        near_start = [row for row in odometry if abs(row[0] - result['plan_start_s']) <= 0.1]
        if near_start:
            mean = [sum(col) / len(near_start) for col in zip(*near_start)]
            result['start_position_error_m'] = math.hypot(mean[1] - start[0],
                                                          mean[2] - start[1])
            result['start_velocity_error_m_s'] = math.hypot(mean[4] - start[7],
                                                            mean[5] - start[8])
        result['predicted_final_error_m'] = plan.get('predicted_final_error_m')
    elif not result['isolated'] and 'unisolated_end_s' in record:
        # The nominal controller flew on: the outcome is where it ended.
        result['mission_end_s'] = float(record['unisolated_end_s'])
        result['final_error_m'] = final_error(odometry, result['mission_end_s'], goal)
    if odometry and 'fault_injected_s' in record:
        at = min(odometry, key=lambda row: abs(row[0] - record['fault_injected_s']))
        result['distance_at_fault_m'] = math.hypot(at[1] - goal[0], at[2] - goal[1])
    # Replanning (issue #7): how often, and why, from the recovery status messages.
    result['replans'] = max((int(s.get('replans') or 0) for s in statuses), default=0)
    reasons = []
    for status in statuses:
        reason = status.get('last_replan_reason')
        if reason and reason not in reasons:
            reasons.append(reason)
    result['replan_reasons'] = reasons
    modes = record.get('modes', [])
    result['stopped_episodes'] = sum(1 for _, mode in modes if mode == 'stopped')
    within = result['final_error_m'] <= REACH_TOLERANCE_M
    if chosen is not None:
        result['reached'] = bool(final_status.get('state') == 'done' and
                                 record.get('failure') is None and within)
    else:
        result['reached'] = bool(not result['isolated'] and record.get('failure') is None and
                                 'mission_end_s' in result and within)
    return result


def flown_metrics(odometry: Sequence, start_s: float, end_s: float, final_error_m: float,
                  target: Sequence[float], tolerance: float, near: float,
                  horizon: float) -> dict:
    """
    Return the comparison metrics of the one run the vehicle flew, from its odometry.

    The run from start_s (the recovery plan's start) to end_s (the recovery's end): the final
    error is the run's (final_error_m, the mean over the final window); the time to target is
    the first odometry sample within `near` of the target after start_s, counted from start_s,
    `horizon` (T, as the noisy runs count it) if never. One run: no percentile (None), shares
    of 0 or 1.
    """
    rows = np.array([row[:3] for row in odometry if start_s <= row[0] <= end_s], dtype=float)
    if rows.ndim != 2 or len(rows) == 0:
        raise ValueError(f'no odometry between {start_s} and {end_s} s')
    distance = np.hypot(rows[:, 1] - target[0], rows[:, 2] - target[1])
    within = np.flatnonzero(distance <= near)
    return {
        'runs': 1,
        'final_error_mean_m': float(final_error_m),
        'final_error_p95_m': None,
        'final_error_max_m': None,
        'share_within_tolerance': float(final_error_m <= tolerance),
        'share_within_near': float(final_error_m <= near),
        'share_ever_near': float(len(within) > 0),
        'time_to_near_mean_s': float(rows[within[0], 0] - start_s) if len(within) else
        float(horizon),
    }
