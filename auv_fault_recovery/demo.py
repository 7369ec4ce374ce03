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
Recovery demo: start the three nodes, check they come up on the graph, stop them cleanly.

For now it only checks the wiring; it will become the closed-loop fault-recovery demo.
"""

import os
import signal
import subprocess
import sys
import threading
import time

from auv_fault_recovery.ros_env import isolated_ros_env

NODES = ('mock_vehicle_node', 'fault_monitor_node', 'recovery_node')
STARTUP_TIMEOUT_S = 30.0
SHUTDOWN_TIMEOUT_S = 15.0
GRAPH_POLL_S = 0.1


def _start(name: str) -> subprocess.Popen:
    """Start auv_fault_recovery.<name> with this interpreter; the environment is inherited."""
    return subprocess.Popen([sys.executable, '-m', f'auv_fault_recovery.{name}'], env=os.environ)


def _wait_for_nodes(names: tuple[str, ...], procs: list[subprocess.Popen]) -> set[str]:
    """
    Return the nodes not up when all are, at the timeout, or when a process exits early.

    A node is up once it is on the graph and answers a get_parameters call: it is then done
    constructing and spins, so a SIGINT from now on takes the orderly shutdown path.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('recovery_demo_probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    missing = {f'/{name}' for name in names}
    try:
        for fq_name in sorted(missing):
            if not _wait_on_graph(node, fq_name, procs, deadline):
                break
            if _answers(node, executor, fq_name, deadline):
                missing.discard(fq_name)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return {name.lstrip('/') for name in missing}


def _wait_on_graph(node, fq_name: str, procs: list[subprocess.Popen], deadline: float) -> bool:
    """Poll the graph for fq_name until the deadline; False early if a node process exits."""
    poll = threading.Event()  # never set: wait() is the poll period
    while time.monotonic() < deadline:
        if any(proc.poll() is not None for proc in procs):
            return False
        if fq_name in node.get_fully_qualified_node_names():
            return True
        poll.wait(GRAPH_POLL_S)
    return False


def _answers(node, executor, fq_name: str, deadline: float) -> bool:
    """Call fq_name/get_parameters (again every second: a request can be lost while matching)."""
    from rcl_interfaces.srv import GetParameters

    client = node.create_client(GetParameters, f'{fq_name}/get_parameters')
    try:
        if not client.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
            return False
        while (remaining := deadline - time.monotonic()) > 0:
            future = client.call_async(GetParameters.Request())
            executor.spin_until_future_complete(future, timeout_sec=min(1.0, remaining))
            if future.done():
                return True
            future.cancel()
        return False
    finally:
        node.destroy_client(client)


def _stop(procs: dict[str, subprocess.Popen]) -> dict[str, int | None]:
    """SIGINT every node and return its exit code (None if it had to be killed)."""
    for proc in procs.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    codes: dict[str, int | None] = {}
    for name, proc in procs.items():
        try:
            codes[name] = proc.wait(timeout=SHUTDOWN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            codes[name] = None
    return codes


def main() -> int:
    """Run the demo; return 0 when every node came up and exited with code 0 on SIGINT."""
    with isolated_ros_env(keep_existing=True) as domain_id:
        print(f'recovery_demo: ROS_DOMAIN_ID={domain_id}, discovery range LOCALHOST', flush=True)
        procs: dict[str, subprocess.Popen] = {}
        missing = set(NODES)
        try:
            for name in NODES:
                procs[name] = _start(name)
            missing = _wait_for_nodes(NODES, list(procs.values()))
        finally:
            codes = _stop(procs)
    ok = not missing and all(code == 0 for code in codes.values())
    if missing:
        print(f'recovery_demo: not up (on the graph and answering): {", ".join(sorted(missing))}')
    for name, code in codes.items():
        print(f'recovery_demo: {name} exit code {code}')
    print('recovery_demo: ' + ('OK' if ok else 'FAILED'), flush=True)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
