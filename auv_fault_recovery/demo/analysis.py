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
at least the plan's horizon) when a fault was isolated and a plan flown, with status `done`;
when no fault was isolated, the mission's (mission.py: one horizon after the last fault, flown
by the nominal controller). An infeasible fault set (the recovery node failed 'infeasible', the
thrusters left cannot steer the vehicle) is never a success: the end is that of the fallback's
watch, and the result says infeasible = true and which fallback flew.

Several faults (#30): the run's faults are record['injected_faults'] (mission.py), each isolated
when a report of thruster_faults first names its thruster at or after its start; isolated =
true only when every one was. A record of the single-fault demo (record['fault_request'] with
fault_thruster / fault_type / fault_value) reads as one fault.

Attitude and depth (#29): max_tilt_deg and depth_error_m, from the first fault to the run's end
(attitude.tilt_and_depth, what the campaign flights report), the depth error from the start
depth (depth_reference_m, the depth the mission holds).
"""

import math
import re
from typing import Any, Sequence

from auv_fault_recovery.core.model import FaultState
from auv_fault_recovery.demo.attitude import tilt_and_depth
from auv_fault_recovery.fault_injection import VALUED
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


def planned_current(record: dict) -> list | None:
    """
    Return the current estimate (N, E, D m/s) the recovery plan was computed in, if known.

    recovery/plan does not carry it: this is the estimate of the first `planning` status after
    the last fault-set change (when the node asked for the plan), None without one.
    """
    chosen = recovery_plan(record)
    if chosen is None:
        return None
    kinds, since = None, -math.inf
    for _, wall, faults in record.get('faults', []):
        now = tuple(faults.kind(i) for i in range(faults.thruster_count))
        if now != kinds:
            kinds, since = now, wall
    planning = [status for _, wall, status in record.get('statuses', [])
                if since <= wall <= chosen[1] and status.get('state') == 'planning' and
                'current_estimate_ned' in status]
    return [float(x) for x in planning[0]['current_estimate_ned']] if planning else None


def injected_entries(record: dict) -> list:
    """Return the run's faults as dicts (thruster, kind, value; name and sim_s when known)."""
    if 'injected_faults' in record:
        return list(record['injected_faults'])
    request = record.get('fault_request') or {}
    if request.get('fault_type') in (None, 'none'):
        return []
    return [{'thruster': int(request['fault_thruster']), 'kind': request['fault_type'],
             'value': float(request.get('fault_value', 0.0)),
             'sim_s': record.get('fault_injected_s', request.get('fault_start_time'))}]


def injected_fault_state(record: dict, thruster_count: int) -> FaultState | None:
    """Return the whole fault set the demo injected (every fault, whatever its start), or None."""
    state = None
    for entry in injected_entries(record):
        kind = entry['kind']
        state = (state or FaultState.healthy(thruster_count)).with_fault(
            int(entry['thruster']), kind=kind,
            value=float(entry.get('value', 0.0)) if kind in VALUED else None)
    return state


def fault_specs(record: dict, names: Sequence[str] | None = None) -> list:
    """Return each fault as --add-fault writes it, e.g. 'sway:partial:0.5@9' (mission time)."""
    specs = []
    start = record.get('mission_start_s')
    for entry in injected_entries(record):
        name = entry.get('name') or (names[int(entry['thruster'])] if names else
                                     str(entry['thruster']))
        value = f':{float(entry["value"]):g}' if entry['kind'] in VALUED else ''
        at = entry.get('start_s')
        if at is None and start is not None and entry.get('sim_s') is not None:
            at = float(entry['sim_s']) - float(start)
        specs.append(f'{name}:{entry["kind"]}{value}' + (f'@{at:g}' if at is not None else ''))
    return specs


def isolations(record: dict) -> list:
    """
    Return, per injected fault, when the monitor first named its thruster at or after its start.

    [{'name', 'kind', 'injected_s', 'isolated_s' (None: never), 'reported'}]; the time is the
    sim time at which the report arrived.
    """
    rows = []
    for entry in injected_entries(record):
        index = int(entry['thruster'])
        injected = entry.get('sim_s')
        injected = float(injected) if injected is not None else -math.inf
        first = next(((sim, faults) for sim, _, faults in record.get('faults', [])
                      if sim >= injected - 1e-6 and faults.kind(index) != 'healthy'), None)
        rows.append({'name': entry.get('name', str(index)), 'kind': entry['kind'],
                     'injected_s': injected, 'isolated_s': None if first is None else first[0],
                     'reported': None if first is None else first[1].kind(index)})
    return rows


def wrongly_named(record: dict, names: Sequence[str]) -> list:
    """Return the thrusters a fault report named that no injected fault broke."""
    broken = {int(entry['thruster']) for entry in injected_entries(record)}
    named = {i for _, _, faults in record.get('faults', []) for i in range(faults.thruster_count)
             if faults.kind(i) != 'healthy'}
    return [names[i] if i < len(names) else str(i) for i in sorted(named - broken)]


FALLBACK = re.compile(r'fallback \((\w+)\)')


def analyse_run(record: dict) -> dict:
    """Return the run's measurements: detection, planning, final error, success."""
    goal = record['goal']
    detected = 'fault_detected_s' in record
    rows = isolations(record)
    result: dict[str, Any] = {'reached': False, 'isolated': False, 'detected': detected,
                              'final_error_m': math.nan, 'detect_s': math.nan,
                              'plan_s': math.nan, 'selected': None,
                              'faults': fault_specs(record, record.get('thruster_names')),
                              'isolations': rows,
                              'infeasible': False, 'fallback': None}
    # Every fault isolated (a record without the list: the single fault, when detected).
    result['isolated'] = bool(detected and all(r['isolated_s'] is not None for r in rows))
    if detected:
        result['detect_s'] = record['fault_detected_s'] - record['fault_injected_s']
    statuses = [s for _, _, s in record.get('statuses', [])]
    final_status = statuses[-1] if statuses else {}
    result['final_state'] = final_status.get('state')
    result['final_reason'] = final_status.get('reason')
    odometry = record.get('odometry', [])
    if 'infeasible_s' in record:
        reason = str(record.get('infeasible_reason') or final_status.get('reason') or '')
        match = FALLBACK.search(reason)
        result.update(infeasible=True, infeasible_reason=reason,
                      fallback=match.group(1) if match else 'unknown',
                      infeasible_s=float(record['infeasible_s']))
        end = float(record.get('fallback_end_s', record.get('sim_time', math.nan)))
        result['mission_end_s'] = end
        result['final_error_m'] = final_error(odometry, end, goal)
        window = [row[3] for row in odometry if end - FINAL_WINDOW_S <= row[0] <= end]
        at = min(odometry, key=lambda row: abs(row[0] - result['infeasible_s']), default=None)
        result['depth_at_infeasible_m'] = at[3] if at is not None else math.nan
        result['final_depth_m'] = sum(window) / len(window) if window else math.nan
    chosen = recovery_plan(record)
    if chosen is not None and not result['infeasible']:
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
    elif not detected and 'unisolated_end_s' in record:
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
    # Tilt and depth (#29) from the first fault to the run's end, as the campaigns measure them.
    reference = record.get('start') or goal
    result['depth_reference_m'] = float(reference[2]) if len(reference) > 2 else math.nan
    result['max_tilt_deg'], result['depth_error_m'] = tilt_and_depth(
        odometry, float(record.get('fault_injected_s', math.nan)), result['depth_reference_m'],
        float(result.get('plan_end_s', result.get('mission_end_s', math.inf))))
    modes = record.get('modes', [])
    result['stopped_episodes'] = sum(1 for _, mode in modes if mode == 'stopped')
    within = result['final_error_m'] <= REACH_TOLERANCE_M
    if result['infeasible']:
        result['reached'] = False       # the fallback gives up the goal
    elif chosen is not None:
        result['reached'] = bool(final_status.get('state') == 'done' and
                                 record.get('failure') is None and within)
    else:
        result['reached'] = bool(not detected and record.get('failure') is None and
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
