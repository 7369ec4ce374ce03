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
Benchmark of issue #16: the NMPC's solve times and CPU share, and the recovery node's.

NMPC: the issue's five scenarios and the sway thruster stuck at 0.3 (the vehicle cannot stop),
each flown `--runs` times for 60 s in closed loop on the core model (`fly_mpc`:
`simulate_step` with the truth vehicle, command noise sigma = 0.02 before saturation, true
state, from rest at (0, 0, 5) m), on the defaults of `MpcSettings` (the mission formulation
with T = 60 s, the flight's end; `--formulation tracking` for the one before issue #28;
deterministic: solves bounded by iterations; their wall and CPU times are measured). The fifth
scenario's truth has damping and thrust x 0.8 and a 0.05 m/s current east, unknown to the
controller; one more row gives it the current as a disturbance estimate would.
  BENCH mpc_solve_s_p50 / _p95: wall time of the warm solves (the cold first solve of each
      run is reported apart); target p95 <= 0.15 s.
  BENCH mpc_cpu_share: CPU seconds of the controller per second of flight, whole 60 s flights.
  BENCH mpc_iterations_p95, mpc_capped_share (warm solves stopped at max_iterations),
      mpc_cpu_per_iteration_s_p95 and mpc_cap_cpu_s = max_iterations x that: the CPU a capped
      warm solve costs, against the node's solve_budget_s (mpc.py's docstring).
Recovery node: the three nodes as console-script processes (loopback DDS, a domain of their
own), nominal driving toward (5, 0, 5) m, surge_port killed after `--fault-after` s of sim time;
the recovery node's CPU time (/proc/PID/stat utime + stime) from the fault to the end of its
plan (status `done` or `failed`), divided by the sim time between them.
  BENCH recovery_cpu_share: target <= 0.25 of one core.
Figures measured on a shared machine are noisy: run it under nice and on a quiet machine for
the record (`--full`: 5 runs per scenario as the issue).
"""

import argparse
import dataclasses
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from auv_fault_recovery.core.control import fly_mpc, mpc_noisy_rollouts, MpcSettings, \
    NmpcController
from auv_fault_recovery.core.model import FaultState, load_default_vehicle
from auv_fault_recovery.core.planning import covariance_metric
from auv_fault_recovery.core.sim import command_noise, initial_state, RolloutSetup
from auv_fault_recovery.ros_env import isolated_ros_env
import numpy as np

DEPTH = 5.0
DURATION_S = 60.0
DT = 0.1
NOISE = 0.02


def truth_vehicle(vehicle, scale: float):
    """Return the vehicle with damping and thrust scaled (bench_replan's model mismatch)."""
    thrusters = tuple(t.with_thrust_scaled(scale) for t in vehicle.thrusters)
    return dataclasses.replace(
        vehicle, quadratic_damping=tuple(d * scale for d in vehicle.quadratic_damping),
        linear_damping=tuple(d * scale for d in vehicle.linear_damping), thrusters=thrusters)


def scenarios(vehicle) -> list:
    """Return (name, truth vehicle, faults, goal, true current, current the MPC assumes)."""
    n = vehicle.thruster_count
    port = FaultState.with_dead(n, [0])
    water = np.array([0.0, 0.05, 0.0])
    mismatch = truth_vehicle(vehicle, 0.8)
    return [
        ('surge_port dead -> (3, 0)', vehicle, port, (3.0, 0.0), None, None),
        ('surge_port dead -> (-2, 4)', vehicle, port, (-2.0, 4.0), None, None),
        ('surge_starboard dead -> (0, 3)', vehicle, FaultState.with_dead(n, [1]), (0.0, 3.0),
         None, None),
        ('surge_port 0.5 -> (3, 0)', vehicle,
         FaultState.healthy(n).with_fault(0, kind='partial', value=0.5), (3.0, 0.0), None,
         None),
        ('row 1 + mismatch 0.8 + current', mismatch, port, (3.0, 0.0), water, None),
        ('  the same, current known', mismatch, port, (3.0, 0.0), water, water),
        ('sway stuck at 0.3 -> (0, 3)', vehicle,
         FaultState.healthy(n).with_fault(4, kind='stuck', value=0.3), (0.0, 3.0), None, None),
    ]


def run_scenarios(options, vehicle) -> dict:
    """Fly every scenario; print the table; return the pooled solve figures."""
    warm_wall, warm_cpu, cold_wall, cold_cpu, iterations = [], [], [], [], []
    cpu_total, flight_total, over, not_converged, solves = 0.0, 0.0, 0, 0, 0
    settings = MpcSettings(formulation=options.formulation)
    print('| scenario | final error mean (m) | p95 (m) | within 0.2 m | time to 0.2 m (s) | '
          'warm solve p50 / p95 (s) | controller CPU share |')
    print('|---|---|---|---|---|---|---|')
    for name, truth, faults, goal, water, estimate in scenarios(vehicle):
        errors, reach, share, walls = [], [], [], []
        for seed in range(options.runs):
            controller = NmpcController(vehicle, faults, (*goal, DEPTH), DEPTH, settings,
                                        current_ned=estimate, mission_end_s=DURATION_S)
            flight = fly_mpc(truth, faults, controller,
                             initial_state(vehicle, position=(0.0, 0.0, DEPTH)), DURATION_S,
                             DT, NOISE, seed, current_ned=water)
            stats = flight.stats
            errors.append(flight.final_error_m)
            reach.append(flight.time_to_tolerance_s)
            share.append(flight.cpu_s / DURATION_S)
            cold_wall.append(stats.solve_wall_s[0])
            cold_cpu.append(stats.solve_cpu_s[0])
            warm_wall += stats.solve_wall_s[1:]
            warm_cpu += stats.solve_cpu_s[1:]
            walls += stats.solve_wall_s[1:]
            iterations += stats.iterations[1:]
            cpu_total += flight.cpu_s
            flight_total += DURATION_S
            over += stats.over_budget
            not_converged += stats.not_converged
            solves += stats.solves
        errors, reach = np.array(errors), np.array(reach)
        finite = reach[np.isfinite(reach)]
        time_text = f'{finite.mean():.1f}' if finite.size else 'never'
        if 0 < finite.size < reach.size:
            time_text += f' ({finite.size}/{reach.size})'
        print(f'| {name} | {errors.mean():.4f} | {np.percentile(errors, 95):.4f} | '
              f'{np.mean(errors <= 0.2):.0%} | {time_text} | {np.median(walls):.3f} / '
              f'{np.percentile(walls, 95):.3f} | {np.mean(share):.3f} |', flush=True)
    print(f'warm solves: {len(warm_wall)}, wall p50 {np.median(warm_wall):.3f} s, p95 '
          f'{np.percentile(warm_wall, 95):.3f} s, max {np.max(warm_wall):.3f} s; CPU p50 '
          f'{np.median(warm_cpu):.3f} s, p95 {np.percentile(warm_cpu, 95):.3f} s; iterations '
          f'p50 {np.median(iterations):.0f}, p95 {np.percentile(iterations, 95):.0f}, max '
          f'{np.max(iterations)}')
    print(f'cold solves: wall {np.min(cold_wall):.2f} to {np.max(cold_wall):.2f} s, CPU '
          f'{np.min(cold_cpu):.2f} to {np.max(cold_cpu):.2f} s')
    print(f'solves {solves}: not converged {not_converged}, over budget (shifted previous '
          f'kept) {over}')
    iterations = np.array(iterations)
    per_iteration = np.array(warm_cpu) / np.maximum(iterations, 1)
    capped = float(np.mean(iterations >= settings.max_iterations))
    per_p95 = float(np.percentile(per_iteration, 95))
    print(f'CPU per iteration of a warm solve: p50 {np.median(per_iteration) * 1e3:.1f} ms, p95 '
          f'{per_p95 * 1e3:.1f} ms; a capped solve ({settings.max_iterations} iterations) '
          f'{settings.max_iterations * per_p95:.3f} s against the node budget '
          f'{settings.solve_budget_s} s; capped {capped:.1%}')
    return {'p50': float(np.median(warm_wall)), 'p95': float(np.percentile(warm_wall, 95)),
            'cpu_share': cpu_total / flight_total,
            'iterations_p95': float(np.percentile(iterations, 95)), 'capped': capped,
            'per_iteration_p95': per_p95, 'cap_cpu': settings.max_iterations * per_p95}


def proxy_check(options, vehicle) -> None:
    """Compare the robustness proxy with the NMPC's own noisy runs on the same noise."""
    print(f'robustness proxy against the NMPC itself: {options.proxy_runs} runs of 60 s, '
          f'sigma = {options.proxy_noise} (noise_std of the recovery), common noise')
    print('| scenario | method | final error mean (m) | p95 (m) | within 0.2 m | '
          'C = prod diag Q (m^4) | mean time to 2 cm (s) | CPU (s) |')
    print('|---|---|---|---|---|---|---|---|')
    rows = scenarios(vehicle)
    for name, truth, faults, goal, water, estimate in [*rows[:4], rows[-1]]:
        start = initial_state(vehicle, position=(0.0, 0.0, DEPTH))
        setup = RolloutSetup(vehicle, faults, tuple(start), goal)
        noise = command_noise(setup, options.proxy_runs, options.proxy_noise, seed=0)
        controller = NmpcController(vehicle, faults, (*goal, DEPTH), DEPTH,
                                    mission_end_s=setup.horizon)
        started = time.process_time()
        proxy = mpc_noisy_rollouts(controller, setup, noise)
        proxy_cpu = time.process_time() - started
        figures = {'proxy': (proxy.final_state[:, :2], proxy.time_to_target, proxy_cpu)}
        finals, times, cpu = [], [], 0.0
        for run in range(options.proxy_runs):
            flight = fly_mpc(vehicle, faults, controller, start, setup.horizon, setup.dt,
                             noise=noise[run], tolerance_m=setup.tolerance)
            finals.append(flight.final_state[:2])
            times.append(flight.time_to_tolerance_s)
            cpu += flight.cpu_s
        figures['NMPC'] = (np.array(finals), np.array(times), cpu)
        for method, (final, reach, seconds) in figures.items():
            errors = np.linalg.norm(final - np.array(goal), axis=1)
            spread = covariance_metric(np.cov(final.T, ddof=1), 'product')
            mean_time = np.where(np.isfinite(reach), reach, setup.horizon).mean()
            print(f'| {name} | {method} | {errors.mean():.4f} | '
                  f'{np.percentile(errors, 95):.4f} | {np.mean(errors <= 0.2):.0%} | '
                  f'{spread:.2e} | {mean_time:.1f} | {seconds:.2f} |', flush=True)


def process_cpu_s(pid: int) -> float:
    """Return utime + stime of a process, s (/proc/PID/stat fields 14 and 15)."""
    text = Path(f'/proc/{pid}/stat').read_text()
    fields = text[text.rindex(')') + 2:].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def script(name: str) -> str:
    """Return the console script of a node beside this interpreter."""
    return str(Path(sys.executable).parent / name)


def recovery_cpu_share(options) -> float:
    """Run the three nodes, kill surge_port, return the recovery node's CPU per sim second."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String
    from builtin_interfaces.msg import Time

    from auv_fault_recovery import conversions

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sim = ['--ros-args', '-p', 'use_sim_time:=true']
    quiet = {'stdout': subprocess.DEVNULL, 'stderr': subprocess.DEVNULL}
    processes = [subprocess.Popen([script('mock_vehicle_node'), '--ros-args', '-p',
                                   'initial_z:=5.0', '-p',
                                   f'real_time_factor:={options.rtf}'], **quiet),
                 subprocess.Popen([script('fault_monitor_node'), *sim], **quiet),
                 subprocess.Popen([script('recovery_node'), *sim], **quiet)]
    recovery_pid = processes[2].pid
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_mpc', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    clock = {'t': math.nan}
    moved = threading.Event()
    ended = threading.Event()
    end = {}

    def on_clock(msg) -> None:
        clock['t'] = msg.clock.sec + 1e-9 * msg.clock.nanosec
        if clock['t'] >= options.fault_after:
            moved.set()

    def on_status(msg) -> None:
        status = json.loads(msg.data)
        if status.get('state') in ('done', 'failed') and not ended.is_set() and 'fault' in end:
            end.update(cpu=process_cpu_s(recovery_pid), t=clock['t'],
                       state=status['state'], reason=status.get('reason'),
                       distance=status.get('distance_to_goal_m'))
            ended.set()

    node.create_subscription(Clock, '/clock', on_clock, 10)
    node.create_subscription(String, 'recovery/status', on_status, latched)
    goal = node.create_publisher(conversions.PointStamped, 'goal', latched)
    try:
        mock = AsyncParameterClient(node, 'mock_vehicle_node')
        recovery = AsyncParameterClient(node, 'recovery_node')
        if not (mock.wait_for_services(60.0) and recovery.wait_for_services(60.0)):
            raise RuntimeError('nodes did not come up')
        goal.publish(conversions.goal_to_msg((5.0, 0.0, DEPTH), Time()))
        if not moved.wait(120.0):
            raise RuntimeError('no sim time from the mock vehicle')
        future = mock.set_parameters_atomically([Parameter('fault_thruster', value=0),
                                                 Parameter('fault_type', value='dead')])
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(30.0) or not future.result().result.successful:
            raise RuntimeError('fault injection refused')
        end['fault'] = (process_cpu_s(recovery_pid), clock['t'])
        if not ended.wait(options.timeout):
            raise RuntimeError(f'the recovery did not end within {options.timeout} s')
        cpu = end['cpu'] - end['fault'][0]
        covered = end['t'] - end['fault'][1]
        print(f'recovery node: {end["state"]} ({end["reason"]}), final distance '
              f'{end["distance"]:.3f} m; CPU {cpu:.2f} s over {covered:.1f} s of sim time '
              f'from the fault (real-time factor {options.rtf})')
        return cpu / covered
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        for process in processes:
            process.send_signal(signal.SIGINT)
        for process in processes:
            try:
                process.wait(timeout=15.0)
            except subprocess.TimeoutExpired:
                process.kill()


def main() -> None:
    """Run the benchmark and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--runs', type=int, default=2, help='noisy runs per scenario')
    parser.add_argument('--full', action='store_true', help='5 runs per scenario (the issue)')
    parser.add_argument('--rtf', type=float, default=4.0, help="the mock vehicle's real-time "
                        'factor in the recovery run')
    parser.add_argument('--fault-after', type=float, default=4.5, help='sim s of nominal '
                        'driving before the fault')
    parser.add_argument('--timeout', type=float, default=300.0, help='wall s for the recovery')
    parser.add_argument('--skip-nodes', action='store_true', help='no recovery node run')
    parser.add_argument('--only-nodes', action='store_true', help='only the recovery node run')
    parser.add_argument('--proxy', action='store_true', help='only compare the robustness '
                        'proxy with the noisy runs of the NMPC itself')
    parser.add_argument('--proxy-runs', type=int, default=10)
    parser.add_argument('--proxy-noise', type=float, default=0.05)
    parser.add_argument('--formulation', choices=('mission', 'tracking'), default='mission',
                        help="the NMPC's cost (mpc.py): mission (default) or tracking (before "
                        '#28)')
    options = parser.parse_args()
    if options.full:
        options.runs = 5
    if options.proxy:
        proxy_check(options, load_default_vehicle())
        return
    figures = {'p50': math.nan, 'p95': math.nan, 'cpu_share': math.nan,
               'iterations_p95': math.nan, 'capped': math.nan, 'per_iteration_p95': math.nan,
               'cap_cpu': math.nan}
    if not options.only_nodes:
        started = time.perf_counter()
        figures = run_scenarios(options, load_default_vehicle())
        print(f'({time.perf_counter() - started:.0f} s)', flush=True)
    share = math.nan
    if not options.skip_nodes:
        with isolated_ros_env(keep_existing=True):
            os.environ.setdefault('RCUTILS_LOGGING_SEVERITY', 'WARN')
            share = recovery_cpu_share(options)
    print(f'BENCH mpc_solve_s_p50 {figures["p50"]:.3f}')
    print(f'BENCH mpc_solve_s_p95 {figures["p95"]:.3f}')
    print(f'BENCH mpc_cpu_share {figures["cpu_share"]:.3f}')
    print(f'BENCH mpc_iterations_p95 {figures["iterations_p95"]:.0f}')
    print(f'BENCH mpc_capped_share {figures["capped"]:.3f}')
    print(f'BENCH mpc_cpu_per_iteration_s_p95 {figures["per_iteration_p95"]:.4f}')
    print(f'BENCH mpc_cap_cpu_s {figures["cap_cpu"]:.3f}')
    print(f'BENCH recovery_cpu_share {share:.3f}')


if __name__ == '__main__':
    main()
