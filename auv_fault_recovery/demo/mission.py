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
The demo's mission: start the nodes, send the goal, break the thrusters, follow the recovery.

The sequence (mission.run): start the three node processes and wait until each answers its
parameter service; read every node's parameters; wait until the clock runs steadily at the asked
real-time factor (the recovery node scales its plan lead by the rate it measures); publish the
goal (mission time 0) and set the faults (args.faults, one or more) on the mock vehicle through
its parameter service, all at once in its fault arrays, each with its start time = mission start
+ its mission time (sim); then follow the run with a live progress line until it ends:
  - the recovery node reports done or failed after a plan (the recovery's end), once the last
    fault has started, or
  - the fault set is infeasible (the recovery node fails with 'infeasible: ... lost directions')
    and flies its fallback: the mission watches it for fallback_watch_s (surface: until the
    vehicle is up, at most the ascent's time + FALLBACK_MARGIN_S) and ends, or
  - no fault was isolated: the fault monitor reported none of them within DETECT_TIMEOUT_S of
    the first, so the nominal controller flies on (the demo says so once) and the mission ends
    one recovery horizon (horizon_s) after the last fault, the time a recovery would have had;
    a later isolation starts the recovery as usual, or
  - a node process exits, or the wall-clock timeout.
A thruster the nominal controller hardly commands gives the monitor no evidence (its guard): on
the default straight course that is the sway and the heave thrusters.
"""

import argparse
import math
from pathlib import Path
import sys
import time
from typing import Any

from auv_fault_recovery import fault_injection
from auv_fault_recovery.core.model import describe_faults
from auv_fault_recovery.demo.observer import Observer
from auv_fault_recovery.demo.processes import NODES, start_nodes, STARTUP_TIMEOUT_S, \
    stop_nodes
from auv_fault_recovery.demo.scenario import node_arguments, START

STEADY_CLOCK_S = 2.0                    # wall s of clock at the wanted rate before the goal
STEADY_TIMEOUT_S = 30.0
DETECT_TIMEOUT_S = 10.0                 # sim s after the fault: then 'not isolated'
REFRESH_S = 0.25                        # progress line refresh, wall
PLAIN_PERIOD_S = 2.0                    # period of plain progress lines when not on a TTY
FALLBACK_WATCH_S = 10.0                 # sim s of a hold_depth or stop fallback watched
FALLBACK_MARGIN_S = 10.0                # sim s beyond the surfacing ascent's own time
SURFACED_M = 0.1                        # depth at which a surfacing vehicle is up, m


class Progress:
    """One live progress line: rewritten in place on a TTY, plain periodic lines otherwise."""

    def __init__(self, stream=None) -> None:
        self.stream = stream or sys.stdout
        self.tty = self.stream.isatty()
        self._width = 0
        self._last_phase = None
        self._last_print = -math.inf

    def update(self, text: str, phase: str) -> None:
        """Show text; phase is the state without the changing numbers."""
        now = time.monotonic()
        if self.tty:
            self.stream.write('\r' + text.ljust(self._width))
            self._width = max(self._width, len(text))
            self.stream.flush()
        elif phase != self._last_phase or now - self._last_print >= PLAIN_PERIOD_S:
            self.stream.write(text + '\n')
            self.stream.flush()
            self._last_print = now
        self._last_phase = phase

    def end(self) -> None:
        """Finish the line (a TTY keeps the last state on screen)."""
        if self.tty and self._width:
            self.stream.write('\n')
            self.stream.flush()
        self._width = 0


def progress_text(sim: float, mission_start: float, status: dict | None, detected,
                  names: tuple, distance: float, horizon: float,
                  not_isolated: bool = False) -> tuple:
    """Return (line, phase) for the progress display (not_isolated: past the detect timeout)."""
    state = (status or {}).get('state', 'idle')
    if state == 'planning':
        generation = status.get('generation')
        best = status.get('best_cost')
        label = 'planning' + (f' gen {generation}' if generation is not None else '') + \
            (f' best J {best:.2f}' if isinstance(best, (int, float)) else '')
        phase = 'planning'
    elif state == 'executing':
        t = status.get('plan_time_s')
        if isinstance(t, (int, float)) and t < 0:
            label = f'executing in {-t:.1f} s (hold)'
        elif isinstance(t, (int, float)):
            label = f'executing t={t:.1f}/{horizon:.0f} s'
        else:
            label = 'executing'
        phase = 'executing'
    elif state in ('done', 'failed', 'waiting'):
        label = state + (f': {status.get("reason")}' if state != 'done' else '')
        phase = state
    elif detected is not None:
        label = f'fault detected ({describe_faults(detected, names)})'
        phase = 'detected'
    elif not_isolated:
        label = 'nominal, fault not isolated'
        phase = 'not isolated'
    else:
        label = 'nominal'
        phase = 'nominal'
    mission = sim - mission_start if math.isfinite(mission_start) else math.nan
    line = (f'sim {sim:7.2f} s (mission {mission:6.2f} s) | {label[:60]:<44} | '
            f'distance {distance:6.3f} m')
    return line, phase


def _latest(store: list):
    return store[-1][2] if store else None


def fault_request(faults: list, mission_start: float, names: tuple) -> dict:
    """Return the mock vehicle's fault arrays for these faults (start: mission time + start)."""
    return {'fault_thrusters': [names[f.thruster] for f in faults],
            'fault_types': [f.kind for f in faults],
            'fault_values': [float(f.value) for f in faults],
            'fault_start_times': [float(mission_start + f.start_s) for f in faults]}


def injected_faults(faults: list, mission_start: float, names: tuple) -> list:
    """Return the faults as the record keeps them: as_dict, with the sim time of each start."""
    return [{**f.as_dict(names), 'sim_s': float(mission_start + f.start_s)} for f in faults]


def fallback_watch_s(recovery_parameters: dict, depth: float) -> float:
    """Return how long (sim s) the mission watches the fallback of an infeasible fault set."""
    if recovery_parameters.get('infeasible_action', 'surface') != 'surface':
        return FALLBACK_WATCH_S
    rate = float(recovery_parameters.get('surface_rate_mps', 0.1))
    ascent = max(0.0, depth) / rate if rate > 0.0 else 0.0
    return ascent + FALLBACK_MARGIN_S


def is_infeasible(status: dict | None) -> bool:
    """Return whether a recovery status is the failure of an unsteerable fault set."""
    return bool(status) and status.get('state') == 'failed' and \
        str(status.get('reason') or '').startswith('infeasible')


def run(args: argparse.Namespace, output: Path, vehicle) -> dict:
    """Run the scenario on the three nodes; return everything recorded and measured."""
    names = vehicle.thruster_names
    arguments = node_arguments(args)
    goal = (float(args.goal[0]), float(args.goal[1]), START[2])
    record: dict[str, Any] = {'node_arguments': arguments, 'goal': list(goal),
                              'start': list(START), 'failure': None,
                              'thruster_names': list(names)}
    observer = Observer(vehicle.thruster_count)
    processes: dict = {}
    progress = Progress()
    wall_started = time.monotonic()
    try:
        processes = start_nodes(arguments, output / 'logs')
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        for name in NODES:
            if not observer.wait_ready(name, deadline, processes):
                codes = {n: p.poll() for n, p in processes.items()}
                record['failure'] = f'{name} did not come up (exit codes so far: {codes}); ' \
                    f'see {output / "logs"}'
                return record
        record['startup_wall_s'] = time.monotonic() - wall_started
        print(f'recovery_demo: nodes up after {record["startup_wall_s"]:.1f} s wall: '
              f'{", ".join(NODES)}', flush=True)
        for name, key in (('recovery_node', 'recovery_parameters'),
                          ('mock_vehicle_node', 'mock_parameters'),
                          ('fault_monitor_node', 'monitor_parameters')):
            record[key] = observer.get_parameters(name, observer.list_parameters(name))

        # The recovery node scales its plan lead by the clock rate it measures: let it settle.
        steady = observer.wait_for(
            lambda: observer.clock_rate(STEADY_CLOCK_S) >= 0.8 * args.rtf, STEADY_TIMEOUT_S)
        rate = observer.clock_rate(STEADY_CLOCK_S)
        record['clock_rate'] = rate
        if not steady:
            print(f'recovery_demo: warning: the clock runs at {rate:.2f}x, not the '
                  f'{args.rtf:g}x asked for (busy machine?)', flush=True)

        mission_start = observer.sim_time
        observer.publish_goal(goal)
        request = fault_request(args.faults, mission_start, names)
        starts = request['fault_start_times']
        fault_time, last_fault_time = min(starts), max(starts)
        ok, reason = observer.set_parameters('mock_vehicle_node', request)
        set_at = observer.sim_time
        record.update(mission_start_s=mission_start, fault_injected_s=fault_time,
                      last_fault_injected_s=last_fault_time, fault_request=request,
                      injected_faults=injected_faults(args.faults, mission_start, names),
                      fault_request_answered_s=set_at)
        if not ok:
            record['failure'] = f'the mock vehicle rejected the faults: {reason}'
            return record
        if set_at > fault_time:
            print(f'recovery_demo: warning: the fault request was answered at sim '
                  f'{set_at:.2f} s, after its start time {fault_time:.2f} s', flush=True)
        print(f'recovery_demo: goal ({goal[0]:g}, {goal[1]:g}, {goal[2]:g}) m NED sent at sim '
              f'{mission_start:.2f} s; faults (mission time): '
              f'{fault_injection.describe(args.faults, names)}', flush=True)

        horizon = float(record['recovery_parameters']['horizon_s'])
        lead = (float(record['recovery_parameters']['deadline_s']) +
                float(record['recovery_parameters']['start_margin_s']))
        # A busy machine runs the clock slower than asked: expect the rate it measured.
        expected_rate = min(args.rtf, rate) if math.isfinite(rate) and rate > 0.0 else args.rtf
        expected_wall = (last_fault_time - mission_start + horizon + 5.0) / expected_rate + \
            lead + 10.0
        timeout = args.timeout if args.timeout is not None else 3.0 * expected_wall + 60.0
        run_deadline = time.monotonic() + timeout
        detected = None
        thrusters = sorted({f.thruster for f in args.faults})
        fallback_end = math.inf         # sim s: the end of the watch of an infeasible set

        def terminal() -> bool:
            status = _latest(observer.statuses)
            if is_infeasible(status):
                return observer.sim_time >= fallback_end or surfaced()
            return status is not None and status.get('state') in ('done', 'failed') and \
                bool(observer.plans or status.get('state') == 'failed') and \
                observer.sim_time > last_fault_time

        def surfaced() -> bool:
            action = record['recovery_parameters'].get('infeasible_action', 'surface')
            return action == 'surface' and bool(observer.odometry) and \
                observer.odometry[-1][3] <= SURFACED_M

        # Without an isolated fault the nominal controller flies on; the mission then ends one
        # recovery horizon after the last fault, the time a recovery would have had.
        unisolated_end = last_fault_time + horizon
        not_isolated = False

        def unisolated_done() -> bool:
            return detected is None and observer.sim_time >= unisolated_end

        while True:
            changed = len(observer.statuses) + len(observer.faults)
            observer.wait_for(lambda: terminal() or unisolated_done() or
                              len(observer.statuses) + len(observer.faults) != changed,
                              REFRESH_S)
            snap_sim = observer.sim_time
            if detected is None:
                for sim, wall, faults in list(observer.faults):
                    if any(faults.kind(i) != 'healthy' for i in thrusters) and \
                            sim >= fault_time - 1e-6:
                        detected = faults
                        record['fault_detected_s'] = sim
                        record['fault_detected_wall'] = wall
                        record['detected_faults'] = describe_faults(faults, names)
                        break
            status = _latest(observer.statuses)
            odometry = observer.odometry[-1] if observer.odometry else None
            distance = math.nan if odometry is None else math.hypot(
                odometry[1] - goal[0], odometry[2] - goal[1])
            line, phase = progress_text(snap_sim, mission_start,
                                        status if detected is not None else None,
                                        detected, names, distance, horizon,
                                        not_isolated=not_isolated and detected is None)
            progress.update(line, phase)
            if is_infeasible(status) and 'infeasible_s' not in record:
                depth = observer.odometry[-1][3] if observer.odometry else START[2]
                watch = fallback_watch_s(record['recovery_parameters'], depth)
                fallback_end = snap_sim + watch
                record.update(infeasible_s=snap_sim, fallback_end_s=fallback_end,
                              infeasible_reason=status.get('reason'))
                progress.end()
                print(f'recovery_demo: {status.get("reason")}; watching the fallback for up '
                      f'to {watch:.0f} s sim', flush=True)
            if terminal():
                if is_infeasible(status):
                    record['fallback_end_s'] = min(fallback_end, observer.sim_time)
                elif status.get('state') == 'failed':
                    record['failure'] = f'recovery_node failed: {status.get("reason")}'
                break
            if detected is None and not not_isolated and \
                    snap_sim > fault_time + DETECT_TIMEOUT_S:
                not_isolated = True
                progress.end()
                print(f'recovery_demo: the fault monitor has isolated none of '
                      f'{", ".join(names[i] for i in thrusters)} within {DETECT_TIMEOUT_S:g} s '
                      'sim of the first fault (a thruster the nominal '
                      'controller hardly commands gives it no evidence: its guard); the nominal '
                      f'controller flies on to sim {unisolated_end:.2f} s, one horizon after '
                      'the last fault, and the faults are reported not isolated', flush=True)
            if unisolated_done():
                record['unisolated_end_s'] = unisolated_end
                break
            if time.monotonic() > run_deadline:
                record['failure'] = f'timeout after {timeout:.0f} s wall'
                break
            dead = [n for n, p in processes.items() if p.poll() is not None]
            if dead:
                record['failure'] = f'node process(es) exited early: {dead}; see the logs'
                break
        progress.end()
        record['run_wall_s'] = time.monotonic() - wall_started
    finally:
        progress.end()
        snapshot = observer.snapshot()
        record['exit_codes'] = stop_nodes(processes) if processes else {}
        observer.close()
    record.update(snapshot)
    return record
