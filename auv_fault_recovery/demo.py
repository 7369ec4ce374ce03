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
    """Return the names still missing from the ROS graph when found or at the timeout."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('recovery_demo_probe', context=context)
    wanted = {f'/{name}' for name in names}
    missing = set(wanted)
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    poll = threading.Event()  # never set: wait() is the poll period
    try:
        while missing and time.monotonic() < deadline:
            if any(proc.poll() is not None for proc in procs):
                break
            missing = wanted - set(node.get_fully_qualified_node_names())
            if missing:
                poll.wait(GRAPH_POLL_S)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return {name.lstrip('/') for name in missing}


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
        print(f'recovery_demo: not seen on the graph: {", ".join(sorted(missing))}')
    for name, code in codes.items():
        print(f'recovery_demo: {name} exit code {code}')
    print('recovery_demo: ' + ('OK' if ok else 'FAILED'), flush=True)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
