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
Shared pytest set-up: ROS 2 isolation for the whole session, and fixtures for ROS tests.

At import time, before any test module can import rclpy, this file sets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and claims a ROS_DOMAIN_ID for the session, both in
os.environ so that node subprocesses inherit them. rclpy itself is imported only by the ROS
fixtures, so `pytest -m "not ros"` runs the pure core tests without ROS.
"""

from collections.abc import Callable
from collections.abc import Iterator
import contextlib
import os
from pathlib import Path
import subprocess
from typing import Any

from auv_fault_recovery.ros_env import isolated_ros_env
import pytest
from repo_paths import console_script

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
_SESSION_ENV = contextlib.ExitStack()
ROS_DOMAIN_ID = _SESSION_ENV.enter_context(isolated_ros_env())

ROS_FIXTURES = {'ros_context', 'probe', 'start_node'}
STOP_TIMEOUT_S = 15.0


def pytest_report_header(config: pytest.Config) -> str:
    return f'ROS_DOMAIN_ID={ROS_DOMAIN_ID} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST'


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test that uses a ROS fixture with `ros`."""
    for item in items:
        if ROS_FIXTURES.intersection(getattr(item, 'fixturenames', ())):
            item.add_marker(pytest.mark.ros)


def pytest_unconfigure(config: pytest.Config) -> None:
    _SESSION_ENV.close()


@pytest.fixture(scope='session')
def ros_context() -> Iterator[Any]:
    """Return an rclpy Context initialised for the session (no signal handlers installed)."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def probe() -> Iterator[Any]:
    """Return a probe.Probe (own context, node, executor thread), closed at teardown."""
    from probe import Probe

    with Probe() as test_probe:
        yield test_probe


@pytest.fixture
def start_node(tmp_path: Path) -> Iterator[Callable[..., subprocess.Popen]]:
    """
    Return a function that runs a console script of the package as a subprocess.

    Call it as start_node(name, *ros_args); ros_args go after --ros-args. The subprocess
    inherits the environment (domain id, LOCALHOST). Its stderr (ROS logging) goes to
    `proc.stderr_path`, copied to this test's stderr at teardown. Nodes still running at
    teardown get SIGINT, then SIGKILL if they do not exit in time; the test fails at teardown if
    a node's shutdown watchdog fired (node_process.stop_processes).
    """
    from node_process import stop_processes

    procs: list[subprocess.Popen] = []

    def start(name: str, *ros_args: str) -> subprocess.Popen:
        cmd = [str(console_script(name))]
        if ros_args:
            cmd += ['--ros-args', *ros_args]
        stderr_path = tmp_path / f'{name}_{len(procs)}.stderr'
        with open(stderr_path, 'w') as stderr:
            proc = subprocess.Popen(cmd, env=os.environ.copy(), stderr=stderr)
        proc.stderr_path = stderr_path
        procs.append(proc)
        return proc

    yield start
    stop_processes(procs, STOP_TIMEOUT_S)


NODE_STARTUP_TIMEOUT_S = 30.0    # wall s for a node subprocess to appear on the graph


@pytest.fixture
def start_in_namespace(request, tmp_path: Path, probe) -> Iterator[Callable[..., Any]]:
    """
    Return run(node, own_clock=False, **params): a node subprocess in this test's namespace.

    run waits until the node is on the graph (failing with its log otherwise) and returns its
    node_process.NodeProcess; own_clock puts it on the clock of this namespace's mock vehicle
    instead of the probe's /clock. Nodes still running at teardown are stopped.
    """
    from node_process import namespace_for, NodeProcess

    started: list = []
    namespace = namespace_for(request)

    def run(node: str, own_clock: bool = False, **params: Any):
        process = NodeProcess(node, namespace, tmp_path / f'{node}.log', params,
                              own_clock=namespace if own_clock else None)
        started.append(process)
        assert probe.wait_for_node(process.name, NODE_STARTUP_TIMEOUT_S), (
            f'{process.name} not up (exit {process.proc.poll()}):\n{process.log()}')
        return process

    yield run
    for process in started:
        if process.proc.poll() is None:
            process.stop()
