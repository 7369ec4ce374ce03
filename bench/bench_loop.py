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
Benchmark: fault injected -> first recovery setpoint, wall time, real-time factor 1 (issue #5).

Starts the three nodes (console scripts, loopback DDS, a domain of their own) for each trial,
drives toward a goal on the mock vehicle's nominal controller, kills surge_port through the mock
vehicle's parameter service and times, from the moment the parameter service accepted the
fault: the fault isolated on thruster_faults, the first setpoint of the recovery node (the safe
hold) and the first setpoint of the plan (a non-zero command on a driven thruster). Prints
`BENCH fault_to_setpoint_s_p50` (to the first plan setpoint; target <= 1.5 s) last.
"""

import argparse
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from auv_fault_recovery.ros_env import isolated_ros_env
import numpy as np

NODES = ('mock_vehicle_node', 'fault_monitor_node', 'recovery_node')


def script(name: str) -> str:
    """Return the console script of a node beside this interpreter."""
    return str(Path(sys.executable).parent / name)


def trial(index: int) -> dict:
    """Run one trial; return the latencies in wall seconds."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    from builtin_interfaces.msg import Time

    from auv_fault_recovery import conversions

    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sim = ['--ros-args', '-p', 'use_sim_time:=true']
    processes = [subprocess.Popen([script('mock_vehicle_node'), '--ros-args', '-p',
                                   'initial_z:=5.0', '-p', f'seed:={index}'],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
                 subprocess.Popen([script('fault_monitor_node'), *sim],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
                 subprocess.Popen([script('recovery_node'), *sim],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_loop', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    events = {'fault': threading.Event(), 'hold': threading.Event(),
              'plan': threading.Event()}
    times: dict = {}

    def on_faults(msg) -> None:
        state = conversions.fault_state_from_msg(msg, 5)
        if state.kind(0) == 'dead' and not events['fault'].is_set():
            times['fault'] = time.monotonic()
            events['fault'].set()

    def on_setpoint(msg) -> None:
        now = time.monotonic()
        if not events['hold'].is_set():
            times['hold'] = now
            events['hold'].set()
        if not events['plan'].is_set() and (msg.data[1] != 0.0 or msg.data[4] != 0.0):
            times['plan'] = now
            events['plan'].set()

    node.create_subscription(Float64MultiArray, 'thruster_faults', on_faults, latched)
    goal = node.create_publisher(conversions.PointStamped, 'goal', latched)
    try:
        mock = AsyncParameterClient(node, 'mock_vehicle_node')
        recovery = AsyncParameterClient(node, 'recovery_node')
        if not (mock.wait_for_services(60.0) and recovery.wait_for_services(60.0)):
            raise RuntimeError('nodes did not come up')
        goal.publish(conversions.goal_to_msg((20.0, 0.0, 5.0), Time()))
        # Some nominal driving first (wall time is sim time here), then the fault.
        threading.Event().wait(3.0)
        node.create_subscription(Float64MultiArray, 'thruster_setpoints', on_setpoint, 10)
        future = mock.set_parameters_atomically([Parameter('fault_thruster', value=0),
                                                 Parameter('fault_type', value='dead')])
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        if not done.wait(10.0) or not future.result().result.successful:
            raise RuntimeError('fault injection refused')
        injected = time.monotonic()
        for name in ('fault', 'hold', 'plan'):
            if not events[name].wait(30.0):
                raise RuntimeError(f'no {name} within 30 s')
        return {name: times[name] - injected for name in ('fault', 'hold', 'plan')}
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
    """Run the trials and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--trials', type=int, default=5)
    options = parser.parse_args()
    with isolated_ros_env(keep_existing=True):
        os.environ.setdefault('RCUTILS_LOGGING_SEVERITY', 'WARN')
        results = []
        for index in range(options.trials):
            result = trial(index)
            results.append(result)
            print(f'trial {index}: fault isolated {result["fault"]:.3f} s, first hold '
                  f'setpoint {result["hold"]:.3f} s, first plan setpoint {result["plan"]:.3f} s',
                  flush=True)
    for name in ('fault', 'hold', 'plan'):
        values = np.array([r[name] for r in results])
        print(f'{name}: p50 {np.median(values):.3f} s, max {values.max():.3f} s')
    print(f'BENCH fault_to_hold_setpoint_s_p50 {np.median([r["hold"] for r in results]):.3f}')
    print(f'BENCH fault_to_setpoint_s_p50 {np.median([r["plan"] for r in results]):.3f}')


if __name__ == '__main__':
    main()
