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
A ROS 2 test probe: its own Context, Node and executor thread, and condition-based waits.

In the spirit of launch_testing_ros's WaitForTopics, for rclpy alone (no launch wheels here).
Every wait blocks on a threading.Condition that the executor thread notifies: on each received
message or service response, and every poll_period_s from a timer so that graph queries are
re-evaluated.
"""

from collections.abc import Callable
import threading
import time
from typing import Any

from rcl_interfaces.srv import GetParameters
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile


def _fully_qualified(name: str) -> str:
    return name if name.startswith('/') else '/' + name


class Inbox:
    """Messages received on one topic, in arrival order."""

    def __init__(self, probe: 'Probe', topic: str) -> None:
        self.topic = topic
        self.messages: list[Any] = []
        self._probe = probe

    def _receive(self, msg: Any) -> None:
        with self._probe.condition:
            self.messages.append(msg)
            self._probe.condition.notify_all()

    def wait_for(self, predicate: Callable[[list[Any]], bool], timeout: float) -> bool:
        """Wait until predicate(messages so far) is true; False at the timeout."""
        return self._probe.wait_for(lambda: predicate(self.messages), timeout)

    def wait_for_count(self, count: int, timeout: float) -> bool:
        """Wait until at least count messages have arrived."""
        return self.wait_for(lambda msgs: len(msgs) >= count, timeout)

    def snapshot(self) -> list[Any]:
        """Return a copy of the messages received so far."""
        with self._probe.condition:
            return list(self.messages)


class Probe:
    """
    A node of its own, spun by a SingleThreadedExecutor in a background thread.

    Single-threaded on purpose: every callback runs in that thread, so once close() has joined
    it no callback is in flight when the executor, the node and the context go (Jazzy's
    MultiThreadedExecutor.shutdown neither waits for its pool's tasks nor joins the pool, and a
    task still running then raises on a destroyed guard condition, rclpy issue #968).
    """

    def __init__(self, name: str = 'test_probe', poll_period_s: float = 0.05) -> None:
        self.condition = threading.Condition()
        self.context = Context()
        rclpy.init(context=self.context)
        self.node: Node = rclpy.create_node(name, context=self.context)
        self._timer = self.node.create_timer(poll_period_s, self._notify)
        self.executor = SingleThreadedExecutor(context=self.context)
        self._stopping = threading.Event()
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name=f'{name}_spin', daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._stopping.is_set() and self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            pass

    def _notify(self) -> None:
        with self.condition:
            self.condition.notify_all()

    def wait_for(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Wait until predicate() is true, re-checked on every notification; False at timeout."""
        with self.condition:
            return self.condition.wait_for(predicate, timeout)

    def node_names(self) -> set[str]:
        """Return the fully qualified names of the nodes on the graph now."""
        return set(self.node.get_fully_qualified_node_names())

    def wait_for_node(self, name: str, timeout: float) -> bool:
        """Wait until the node (e.g. 'recovery_node' or '/ns/recovery_node') is on the graph."""
        fq_name = _fully_qualified(name)
        return self.wait_for(lambda: fq_name in self.node_names(), timeout)

    def wait_for_node_ready(self, name: str, timeout: float, retry_s: float = 1.0) -> bool:
        """
        Wait until the node answers a call to its get_parameters service.

        A node is on the graph as soon as rclpy.Node.__init__ starts, but it answers only once
        construction is done and its executor spins. A SIGINT sent in between may interrupt the
        constructor, so tests that check a clean shutdown wait for this first. The call is
        repeated every retry_s, since a request sent while the service is still matching can be
        lost.
        """
        deadline = time.monotonic() + timeout
        client = self.node.create_client(
            GetParameters, f'{_fully_qualified(name)}/get_parameters')
        try:
            if not self.wait_for(client.service_is_ready, timeout):
                return False
            while (remaining := deadline - time.monotonic()) > 0:
                future = client.call_async(GetParameters.Request())
                future.add_done_callback(lambda _: self._notify())
                if self.wait_for(future.done, min(retry_s, remaining)):
                    return True
                future.cancel()
            return False
        finally:
            self.node.destroy_client(client)

    def wait_for_node_gone(self, name: str, timeout: float) -> bool:
        """Wait until the node has left the graph."""
        fq_name = _fully_qualified(name)
        return self.wait_for(lambda: fq_name not in self.node_names(), timeout)

    def wait_for_publishers(self, topic: str, timeout: float, count: int = 1) -> bool:
        """Wait until the topic has at least count publishers."""
        return self.wait_for(lambda: self.node.count_publishers(topic) >= count, timeout)

    def subscribe(self, topic: str, msg_type: type, qos: QoSProfile | int = 10) -> Inbox:
        """Subscribe to a topic and return the Inbox that collects its messages."""
        inbox = Inbox(self, topic)
        self.node.create_subscription(msg_type, topic, inbox._receive, qos)
        return inbox

    def close(self) -> None:
        """Stop the executor thread, destroy the node and shut the context down."""
        # In this order: the spin thread ends first (a timer of the probe's, a Vehicle's
        # odometry, may be publishing), then nothing runs while the rest goes.
        self._stopping.set()
        self._thread.join(timeout=10.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> 'Probe':
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
