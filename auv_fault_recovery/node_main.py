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

"""The main() of every node: spin until SIGINT or an external shutdown, then shut down."""

import signal
import threading
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


def spin_node(make_node: Callable[[], Node], args: list[str] | None = None,
              before_spin: Callable[[Node], None] | None = None) -> None:
    """
    Create the node, spin it, and shut down in order; exit quietly on SIGINT.

    SIGINT raises KeyboardInterrupt in the main thread; if that happens inside the conversion
    of a message rclpy is taking, pybind11 turns it into a RuntimeError ('Unable to convert
    call argument', seen under load; cf. ros/joint_state_publisher#117). A handler of ours,
    installed before rclpy.init so that rclpy's own handler chains to it, tells the two apart:
    that RuntimeError after a SIGINT is the interrupt, any other one is a real error.
    """
    interrupted = threading.Event()

    def on_sigint(signum: int, frame) -> None:
        interrupted.set()
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_sigint)
    rclpy.init(args=args)
    node: Node | None = None
    try:
        node = make_node()
        if before_spin is not None:
            before_spin(node)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        if not interrupted.is_set():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
