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

"""Recovery node: finds and runs a policy for the thrusters that still work."""

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


class RecoveryNode(Node):
    """Searches for a recovery policy after a fault and commands the remaining thrusters."""

    def __init__(self) -> None:
        super().__init__('recovery_node')
        self.get_logger().info('recovery_node started')


def main(args: list[str] | None = None) -> None:
    """Run the node until SIGINT or an external shutdown, then shut down in order."""
    rclpy.init(args=args)
    node: RecoveryNode | None = None
    try:
        node = RecoveryNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
