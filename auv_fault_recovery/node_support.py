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
Small helpers of the three nodes: stamps on another clock, hardware ids, goal subscriptions.

The warning for stamps on another clock than the node's (clock_disagreement, and ClockCheck,
which logs it once per topic), the namespace as a hardware id prefix (hardware_prefix), and the
goal subscriptions every reliable publisher reaches (subscribe_goals). Imported by the nodes'
modules only, after rclpy (node_main, which must import nothing heavy, does not import this).
"""

from typing import Callable

from geometry_msgs.msg import PointStamped
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

# A stamp this far from the node's clock is on another clock: wall time against sim time
# (1.8e9 s apart), or the clock of another vehicle (a shared /clock). Far above a stamp's normal
# age (the 0.5 s of max_gap_s; 1 s of executor lag at 10x real time).
CLOCK_DISAGREEMENT_S = 10.0


def clocks_disagree(stamp_s: float, now_s: float) -> bool:
    """
    Return True when a stamp is on another clock than the node's (CLOCK_DISAGREEMENT_S apart).

    False while the node clock has not started (sim time before the first /clock message).
    """
    return now_s > 0.0 and abs(stamp_s - now_s) > CLOCK_DISAGREEMENT_S


def clock_disagreement(topic: str, stamp_s: float, now_s: float,
                       use_sim_time: bool) -> str | None:
    """
    Return the warning for stamps on another clock than the node's, or None when they agree.

    None too while the node clock has not started (sim time before the first /clock message).
    The nodes log it once (ClockCheck): a wrong clock source is a set-up error, not a
    per-message one.
    """
    if not clocks_disagree(stamp_s, now_s):
        return None
    if use_sim_time:
        hint = ('this node runs on sim time from /clock: is /clock the clock of this vehicle? '
                'Under a namespace the mock vehicle publishes <namespace>/clock; remap the '
                'nodes of that vehicle to it (-r /clock:=<namespace>/clock, as the launch file '
                'does)')
    else:
        hint = ('this node runs on wall time (use_sim_time false): with the mock vehicle as '
                'the clock source set use_sim_time true (the shipped params files do)')
    return (f'{topic} stamps ({stamp_s:.3f} s) are {abs(stamp_s - now_s):.1f} s from this '
            f"node's clock ({now_s:.3f} s): {hint}. Warned once.")


class ClockCheck:
    """
    Warn once, through the node's logger, when a topic's stamps are on another clock.

    Called with every sample's stamp and the node clock's time. The comparison comes first and
    is all a sample costs: the use_sim_time parameter, which only words the hint, is read once,
    when the clocks disagree; after the warning nothing is checked any more.
    """

    def __init__(self, node: Node, topic: str) -> None:
        self._node = node
        self._topic = topic
        self.warned = False

    def __call__(self, stamp_s: float, now_s: float) -> None:
        """Check one sample's stamp against the node clock's time `now_s`."""
        if self.warned or not clocks_disagree(stamp_s, now_s):
            return
        self.warned = True
        self._node.get_logger().warn(clock_disagreement(
            self._topic, stamp_s, now_s, self._node.get_parameter('use_sim_time').value))


def hardware_prefix(namespace: str) -> str:
    """Return the namespace as a hardware id prefix: 'auv1/' for '/auv1', '' at the root."""
    stripped = namespace.strip('/')
    return f'{stripped}/' if stripped else ''


def subscribe_goals(node: Node, callback: Callable[[PointStamped], None]) -> None:
    """
    Subscribe the node to `goal` (geometry_msgs/PointStamped) for every kind of reliable publisher.

    Two subscriptions, one callback: reliable + volatile takes a goal from any reliable
    publisher, volatile (`ros2 topic pub`'s default) or transient local; reliable + transient
    local (depth 1) also takes a latched publisher's last goal when it was published before
    this node matched, which a volatile subscription never gets (a latched goal sent once at
    start-up, as the demo does). A latched goal reaches both: a message equal to the last one
    taken is dropped. The second subscription's incompatible-QoS event with volatile
    publishers is expected, so it is not logged (rclpy's default warns on every one).
    """
    last: list = [None]

    def on_goal(msg: PointStamped) -> None:
        key = (msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec,
               msg.point.x, msg.point.y, msg.point.z)
        if key == last[0]:
            return
        last[0] = key
        callback(msg)

    node.create_subscription(PointStamped, 'goal', on_goal, QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE))
    node.create_subscription(PointStamped, 'goal', on_goal, QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL),
        event_callbacks=SubscriptionEventCallbacks(incompatible_qos=lambda event: None))
