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
The nodes' lifecycle: managed nodes (rclpy's LifecycleNode) that can start themselves.

The three nodes are ManagedNodes: `ros2 lifecycle get/set` (lifecycle_msgs' GetState and
ChangeState on `<node>/get_state` and `<node>/change_state`) sees and drives them, and the
read-only parameter `autostart` (default true, nav2's lifecycle manager's name for it) makes
node_main's start() configure and activate the node before it spins, so a node started without
a lifecycle manager behaves as before managed nodes. With autostart false the node spins
unconfigured until it is told to configure, then to activate.

What a node does in each state is its own; here is only the order of things, shared:
- constructor: every parameter, publisher, subscription and timer (so `ros2 param` and the
  parameter reference see them in any state); nothing the node outputs is published yet;
- configure: the node's heavy preparation (_prepare; the recovery node compiles its kernels),
  run through node_main.run_abandonable, so a stop signal abandons it wherever the transition
  comes from; a failure is logged and the node stays unconfigured (FAILURE: it can be told to
  configure again);
- activate: the managed publishers (create_lifecycle_publisher) are enabled, then the node's
  outputs start (_start_outputs); deactivate: its outputs stop (_stop_outputs), then the managed
  publishers are disabled, so nothing gets out of them in any other state, even from a worker
  thread;
- cleanup: back to unconfigured, nothing released (configure again is quick: the kernels stay
  compiled); shutdown: finalized, the outputs stopped; the process spins on until it is stopped
  (rclcpp's and nav2's nodes do the same);
- after every transition, _report_state() (the nodes put the state on their status and
  diagnostics), with lifecycle_state already the state the transition leads to.

rclpy turns an exception in a transition callback into the ERROR transition without a word, so
the callbacks here catch the hooks' exceptions, log them and return FAILURE themselves. And
rclpy's change_state service raises for a transition id the current state does not have (a
label it checks), which ended the node: the request is answered success false instead, as
rclcpp does.
"""

import traceback

from auv_fault_recovery.node_main import run_abandonable, stop_requested
from lifecycle_msgs.srv import ChangeState
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

AUTOSTART_DESCRIPTION = (
    "Configure and activate the node as it starts (as nav2 lifecycle_manager's autostart); "
    'false: it starts unconfigured and waits for `ros2 lifecycle set <node> configure`, then '
    '`activate`')
SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE


class ManagedNode(LifecycleNode):
    """A lifecycle node with nav2's autostart; see the module docstring for the hooks' order."""

    def __init__(self, node_name: str, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        # The state as the node's outputs report it (lifecycle_state): a plain str, read by
        # worker threads without a lock.
        self._lifecycle_state = 'unconfigured'
        self.declare_parameter('autostart', True, ParameterDescriptor(
            description=AUTOSTART_DESCRIPTION, read_only=True))
        self._autostart = bool(self.get_parameter('autostart').value)
        self._change_state = self._service_change_state.callback
        self._service_change_state.callback = self._on_change_state

    def _on_change_state(self, request: ChangeState.Request,
                         response: ChangeState.Response) -> ChangeState.Response:
        """Answer change_state as rclpy does, but a transition not available: success false."""
        state = self._machine_state()
        try:
            return self._change_state(request, response)
        except _rclpy.RCLError as error:
            # Also what a transition's event raises on a context a stop shut down: the stop's.
            if stop_requested() or not self.context.ok() or self._machine_state() != state:
                raise
            transition = request.transition.label or f'id {request.transition.id}'
            self.get_logger().warn(f'lifecycle: transition {transition} refused in state '
                                   f'{state}: {error}')
            response.success = False
            return response

    # State ------------------------------------------------------------------------------

    @property
    def autostart(self) -> bool:
        """Return the autostart parameter: whether start() brings the node up."""
        return self._autostart

    @property
    def lifecycle_state(self) -> str:
        """
        Return the node's lifecycle state, as its outputs report it.

        The primary state (unconfigured, inactive, active, finalized), 'configuring' while the
        preparation runs, and during another transition already the state it leads to once
        the node's part of it is done (so that what _report_state publishes is what stays).
        """
        return self._lifecycle_state

    @property
    def active(self) -> bool:
        """Return True while the node is active: only then does it output anything managed."""
        return self._lifecycle_state == 'active'

    def _machine_state(self) -> str:
        """Return the label of the state machine's current state (what get_state answers)."""
        return self._state_machine.current_state[1]

    # Bring-up ---------------------------------------------------------------------------

    def start(self) -> None:
        """
        Bring the node up if autostart is true, else leave it unconfigured; log the outcome.

        node_main calls it before spinning. A stop signal during the configure abandons it
        (node_main.run_abandonable): then nothing is logged, the stop is under way.
        """
        name = self.get_fully_qualified_name()
        if not self._autostart:
            self.get_logger().info(
                f'autostart false: {self._machine_state()}; waiting for `ros2 lifecycle set '
                f'{name} configure`, then `activate`')
            return
        if self.bring_up():
            self.get_logger().info(f'autostart: {self._machine_state()}')
        elif not stop_requested():
            self.get_logger().error(
                f'autostart: {self._machine_state()}, not active (the reason is above); '
                f'`ros2 lifecycle set {name} configure` and `activate` try again')

    def bring_up(self) -> bool:
        """Configure (if unconfigured) and activate (if inactive); return True once active."""
        if self._machine_state() == 'unconfigured' and self.trigger_configure() != SUCCESS:
            return False
        if self._machine_state() == 'inactive':
            self.trigger_activate()
        return self._machine_state() == 'active'

    # Hooks of the nodes -----------------------------------------------------------------

    def _prepare(self) -> None:
        """Do the node's heavy preparation (configure); nothing by default."""

    def _start_outputs(self) -> None:
        """Start what the node outputs (activate, the managed publishers enabled)."""

    def _stop_outputs(self) -> None:
        """Stop what the node outputs (deactivate, shutdown; before the publishers go quiet)."""

    def _report_state(self) -> None:
        """Publish the node's state where it reports it (after every transition)."""

    # Transition callbacks ---------------------------------------------------------------

    def _enter(self, state: str, transition: str) -> None:
        self._lifecycle_state = state
        self.get_logger().info(f'lifecycle: {transition} -> {state}')
        self._report_state()

    def _failed(self, transition: str, back_to: str) -> TransitionCallbackReturn:
        """Log the exception being handled (not a stop's), go back to `back_to`: FAILURE."""
        self._lifecycle_state = back_to
        if not (stop_requested() or not self.context.ok()):
            self.get_logger().error(
                f'lifecycle: {transition} failed, still {back_to}: {traceback.format_exc()}')
        self._report_state()
        return FAILURE

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Run the node's preparation, abandoned at a stop signal: inactive, or FAILURE."""
        self._lifecycle_state = 'configuring'
        self.get_logger().info('lifecycle: configuring')
        try:
            self._report_state()
            prepared = run_abandonable(self._prepare)
            if prepared:
                super().on_configure(state)
        except Exception:  # noqa: B902 - any failure of the preparation: logged, FAILURE
            return self._failed('configure', 'unconfigured')
        if not prepared:            # a stop signal abandoned it: the node is going
            self._lifecycle_state = 'unconfigured'
            return FAILURE
        self._enter('inactive', 'configure')
        return SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Enable the managed publishers, then start the node's outputs: active, or FAILURE."""
        super().on_activate(state)
        self._lifecycle_state = 'active'
        try:
            self._start_outputs()
        except Exception:  # noqa: B902 - logged; the outputs are stopped again, FAILURE
            self._quiet(state)
            return self._failed('activate', 'inactive')
        self._enter('active', 'activate')
        return SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the node's outputs, then disable the managed publishers: inactive, always."""
        self._quiet(state)
        self._enter('inactive', 'deactivate')
        return SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Go back to unconfigured; nothing is released (configure again is quick)."""
        super().on_cleanup(state)
        self._enter('unconfigured', 'cleanup')
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the outputs if active: finalized (no transition leaves it)."""
        if self.active:
            self._quiet(state)
        super().on_shutdown(state)
        self._enter('finalized', 'shutdown')
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """After a transition that raised past the callbacks: outputs stopped, unconfigured."""
        if self.active:
            self._quiet(state)
        self.get_logger().error(f'lifecycle: error processing after {state.label}')
        self._enter('unconfigured', 'error')
        return SUCCESS

    def _quiet(self, state: LifecycleState) -> None:
        """Stop the outputs (an exception is logged: they stop anyway), disable the publishers."""
        self._lifecycle_state = 'inactive'      # first: the outputs' own gates close now
        try:
            self._stop_outputs()
        except Exception:  # noqa: B902 - the managed publishers go quiet below all the same
            self.get_logger().error(f'lifecycle: stopping the outputs failed (the managed '
                                    f'publishers are disabled anyway): {traceback.format_exc()}')
        super().on_deactivate(state)

    def destroy_node(self) -> None:
        """
        Destroy the node and its lifecycle state machine, so that it leaves the graph.

        rclpy's LifecycleNode (Jazzy) never destroys its state machine, which holds the node's
        handle: a destroyed node stayed on the graph until its process ended (an in-process
        node of one test was still seen by the next; cf. ros2/rclpy#1710).
        """
        super().destroy_node()
        self._state_machine.destroy_when_not_in_use()
