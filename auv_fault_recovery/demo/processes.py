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
The demo's processes: the three nodes' console scripts, their environment, start and stop.

Each node runs as its own process (its console script beside this interpreter, else
`python -m`), its stdout and stderr in <report>/logs/<node>.log. The environment keeps DDS on
loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) in a ROS domain of its own: ros_env's
isolated_ros_env claims a free ROS_DOMAIN_ID with a lock for as long as the demo runs (a
non-zero ROS_DOMAIN_ID already exported is kept, so a user can put the demo where they want).
"""

from collections.abc import Iterator
import contextlib
import os
from pathlib import Path
import signal
import subprocess
import sys

from auv_fault_recovery.ros_env import isolated_ros_env, LOCALHOST_ENV

NODES = ('fault_monitor_node', 'recovery_node', 'mock_vehicle_node')
STARTUP_TIMEOUT_S = 120.0               # wall: interpreters, imports, numba cache, discovery
SHUTDOWN_TIMEOUT_S = 20.0               # wall, per node, after SIGINT; then SIGKILL


@contextlib.contextmanager
def ros_environment() -> Iterator[int]:
    """Hold loopback discovery and a claimed ROS_DOMAIN_ID in os.environ; yield the id."""
    with isolated_ros_env(keep_existing=True) as domain_id:
        yield domain_id


def node_command(name: str, parameters: dict) -> list:
    """Return the command line of a node: its console script (or python -m) and --ros-args."""
    script = Path(sys.executable).parent / name
    if script.is_file():
        command = [str(script)]
    else:
        command = [sys.executable, '-m', f'auv_fault_recovery.{name}']
    ros_args = []
    for key, value in parameters.items():
        ros_args += ['-p', f'{key}:={value}']
    return command + (['--ros-args', *ros_args] if ros_args else [])


def start_nodes(arguments: dict, log_dir: Path) -> dict:
    """Start every node with its parameters; stdout and stderr go to log_dir/<node>.log."""
    log_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    env.update(LOCALHOST_ENV)       # already set by ros_environment; never leave loopback
    env.setdefault('ROS_LOG_DIR', str(log_dir / 'ros'))
    env['PYTHONUNBUFFERED'] = '1'
    processes = {}
    for name in NODES:
        log = open(log_dir / f'{name}.log', 'w')
        try:
            processes[name] = subprocess.Popen(node_command(name, arguments[name]), env=env,
                                               stdout=log, stderr=subprocess.STDOUT,
                                               stdin=subprocess.DEVNULL)
        finally:
            log.close()
    return processes


def stop_nodes(processes: dict) -> dict:
    """SIGINT every node; return its exit code (None where it had to be killed)."""
    for process in processes.values():
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
    codes = {}
    for name, process in processes.items():
        try:
            codes[name] = process.wait(timeout=SHUTDOWN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
            codes[name] = None
    return codes
