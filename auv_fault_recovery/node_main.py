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
The main() of every node: spin until SIGINT, SIGTERM or an external shutdown; exit 0.

What has to be survived: a terminal's Ctrl-C under `ros2 launch` sends SIGINT to the whole
process group, so each node gets one SIGINT from the terminal and a second from launch a moment
later; launch escalates to SIGTERM after 5 s and to SIGKILL after 5 s more. Any of them can land
anywhere: in the imports, in rclpy.init, in the node's constructor, while it spins or plans, or
inside destroy_node (where the KeyboardInterrupt of the former handler left a traceback and exit
code -2, issue #12).

So no handler here raises (but in a node's preparation, below). Before rclpy.init (the
imports, which can take seconds) there is nothing to shut down, and a stop signal exits 0 at
once. After it, SIGINT and SIGTERM only set a stop request (`stop_requested`);
rclpy's own handlers, which rclpy.init installs for both signals on top of ours (they call the
previous handler first), shut the context down and wake the executor, so rclpy.spin returns.
spin_node checks the request before rclpy.init, before the node is made, before it starts it
and before it spins; a constructor or a start that fails after a signal (rclpy refuses to
create entities, or to publish a transition, on a context that is shut down) is the stop, not
an error.

The nodes are managed (node_lifecycle.ManagedNode): spin_node calls node.start(), which with
`autostart` true configures and activates the node before it spins; with autostart false it
spins unconfigured and `ros2 lifecycle set` drives it. The one long step, a node's preparation
in its configure transition (the recovery node's warm-up: 28 s of CPU compiling its kernels on
a cold numba cache), runs through run_abandonable, wherever the transition comes from (start(),
or the change_state service while the node spins; both in the main thread): it is abandoned at
a stop signal, the handler raises there, once (issue #32: waiting for it fired the watchdog).
Once the node is destroyed both signals are ignored:
Python resets a signal with a Python handler to its default (terminate) while it finalises,
and a second SIGINT landing there would end the process with -2.

The console scripts should point here (`mock_vehicle_node = auv_fault_recovery.node_main:
mock_vehicle_node`, ...): this module imports nothing heavy, so the handlers are in place
within milliseconds of the interpreter's start, before numpy, numba and rclpy are imported;
the node's module is imported afterwards. Only a signal during the interpreter's own start-up,
before any code of this package runs, still ends the process the default way. (The nodes'
helpers are in node_support, their lifecycle in node_lifecycle: both import rclpy.)

A watchdog backs this up and should never fire: SHUTDOWN_GRACE_S after a stop signal it prints
WATCHDOG_LINE and every thread's traceback to stderr and exits WATCHDOG_EXIT_CODE, never 0
(the tests fail on that line; HANG_ENV makes the shutdown hang to test that). SIGUSR1 prints
every thread's traceback at any time.
"""

import importlib
import os
import signal
import sys
from typing import Callable, TYPE_CHECKING

if TYPE_CHECKING:
    from auv_fault_recovery.node_lifecycle import ManagedNode

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
SHUTDOWN_GRACE_S = 5.0    # launch escalates to SIGTERM after 5 s and to SIGKILL after 10 s
SPIN_WAKE_S = 0.2         # wall s: the longest wait of the executor before it looks again
# Plain flags, no threading.Event: a second signal can run its handler inside the first one's,
# and Event.set() would then wait forever on the lock the first one holds.
# starting: until rclpy.init, nothing to release; warming_up: in run_abandonable; installed:
# install_signal_handlers ran (only then may the handler raise in run_abandonable).
_flags = {'stop': False, 'starting': False, 'warming_up': False, 'installed': False}
WATCHDOG_LINE = 'shutdown did not finish within'   # the tests fail when a node prints it
WATCHDOG_EXIT_CODE = 70                             # EX_SOFTWARE: never the 0 of a clean stop
DUMP_SIGNAL = signal.SIGUSR1                       # prints every thread's traceback to stderr
HANG_ENV = 'AUV_FAULT_RECOVERY_TEST_HANG_IN_SHUTDOWN'


class _StopWhileWarmingUp(BaseException):
    """A stop signal in run_abandonable's work: raised once by the handler, caught there."""


def _on_stop_signal(signum: int, frame) -> None:
    _flags['stop'] = True
    if _flags['starting']:
        # Still importing (the recovery node's imports took over 10 s on a loaded machine, and
        # launch kills at 10 s): no context, no node, nothing to release; exit 0 at once.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    if _flags['warming_up']:
        # The recovery node's warm-up compiles its kernels: 28 s of CPU on a cold numba cache
        # (a fresh clone, or kernels just edited), so a stop that waited for it fired the
        # watchdog (issue #32). Abandon it; only once, so the shutdown itself is never hit.
        _flags['warming_up'] = False
        raise _StopWhileWarmingUp()


def stop_requested() -> bool:
    """Return True once SIGINT or SIGTERM arrived (after install_signal_handlers)."""
    return _flags['stop']


def install_signal_handlers() -> None:
    """
    Make SIGINT and SIGTERM set the stop request; never raise (main thread only).

    Until spin_node calls rclpy.init, a stop signal ends the process at once with code 0.
    """
    if not _flags['stop']:
        _flags['starting'] = True
    _flags['installed'] = True
    for signum in STOP_SIGNALS:
        signal.signal(signum, _on_stop_signal)


def _start_shutdown_watchdog() -> None:
    """
    Exit WATCHDOG_EXIT_CODE if the orderly shutdown has not ended SHUTDOWN_GRACE_S after a stop.

    A backstop that should never fire (issue #32): a hang exits non-zero, with WATCHDOG_LINE and
    the traceback of every thread on stderr, and the tests fail on that line. The thread learns
    of the signal from the wakeup fd that the interpreter's C-level handler writes to, so it
    wakes even when the main thread is stuck in native code and never runs a Python handler.
    If the thread itself cannot run (the GIL held for good), faulthandler's own C thread dumps
    the tracebacks and exits 1 a second later.
    """
    import faulthandler
    import select
    import threading
    import time

    faulthandler.register(DUMP_SIGNAL, all_threads=True)    # on demand: `kill -USR1 <pid>`
    read_fd, write_fd = os.pipe()
    os.set_blocking(read_fd, False)
    os.set_blocking(write_fd, False)
    signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)

    def watch() -> None:
        while not _flags['stop']:
            if select.select([read_fd], [], [], 1.0)[0]:
                os.read(read_fd, 512)
                break
        # Until the process is gone: a hang may come after spin_node, in the interpreter's
        # finalisation (joining threads, atexit); faulthandler's timer ends with it.
        faulthandler.dump_traceback_later(SHUTDOWN_GRACE_S + 1.0, exit=True, file=sys.stderr)
        time.sleep(SHUTDOWN_GRACE_S)
        sys.stderr.write(f'{WATCHDOG_LINE} {SHUTDOWN_GRACE_S:g} s of the stop signal; '
                         f'exiting {WATCHDOG_EXIT_CODE}. The threads:\n')
        sys.stderr.flush()
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        sys.stderr.flush()
        os._exit(WATCHDOG_EXIT_CODE)

    threading.Thread(target=watch, name='shutdown_watchdog', daemon=True).start()


def _hang_if_asked() -> None:
    """Block the shutdown for good when HANG_ENV is 1: the tests' way to make the watchdog fire."""
    if os.environ.get(HANG_ENV) == '1':
        import threading

        threading.Event().wait()


def run_abandonable(work: Callable[[], None]) -> bool:
    """
    Run work() (a node's preparation), abandoned at a stop signal; return False if it was.

    A stop signal during work() raises _StopWhileWarmingUp (once) wherever it runs; the flag is
    set and cleared inside the outer try, so the exception never escapes it. False too when
    the stop came before (work() is not started) or during work() without interrupting it.
    work()'s own exceptions propagate (the caller tells a stop's from a real failure). Only in
    the main thread of a process whose handlers install_signal_handlers put in place (the
    nodes' main()): elsewhere (a node made in process, a transition in another thread) the
    handler cannot raise in work(), which simply runs, and the result is True.
    """
    import threading

    if not _flags['installed'] or threading.current_thread() is not threading.main_thread():
        work()
        return True
    try:
        try:
            _flags['warming_up'] = True
            if not stop_requested():
                work()
        finally:
            _flags['warming_up'] = False
    except _StopWhileWarmingUp:
        return False
    return not stop_requested()


def _spin_until_stop(node: 'ManagedNode') -> None:
    """
    Spin the node until a stop signal or the context's shutdown, waking at least every SPIN_WAKE_S.

    rclpy.spin waits without a timeout and relies on the context's shutdown waking that wait.
    A recovery node on sim time once stayed in the executor's wait 5 s after SIGINT, its
    vehicle's /clock stopped first, and the watchdog ended it (issue #32). A wall-clock bound
    on each wait lets the stop request end the loop whatever wakes the wait set or fails to.
    """
    import rclpy

    executor = rclpy.get_global_executor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not stop_requested():
            executor.spin_once(timeout_sec=SPIN_WAKE_S)
    finally:
        executor.remove_node(node)


def _ignore_signals() -> None:
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)


def spin_node(make_node: Callable[[], 'ManagedNode'], args: list[str] | None = None) -> None:
    """
    Create the node, start it, spin it until a stop signal or an external shutdown, shut down.

    The start is the node's start(): with autostart, configure (the recovery node's warm-up,
    abandoned at a stop signal) and activate; without, nothing (the node waits unconfigured
    for `ros2 lifecycle set`). Returns normally (exit code 0) however many SIGINT and SIGTERM
    arrive, and wherever. An exception that is not caused by the stop (the context shut down
    under a constructor, a start or a callback) propagates.
    """
    install_signal_handlers()
    if stop_requested():
        _ignore_signals()
        return
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=args)
    _flags['starting'] = False
    _start_shutdown_watchdog()
    node = None
    try:
        if stop_requested():
            return
        try:
            node = make_node()
        except Exception:  # noqa: B902 - only when the stop shut the context down under it
            if not (stop_requested() or not rclpy.ok()):
                raise
            return
        if stop_requested():
            return
        try:
            node.start()
        except Exception:  # noqa: B902 - only when the stop shut the context down under it
            if not (stop_requested() or not rclpy.ok()):
                raise
            return
        if stop_requested():
            return
        try:
            _spin_until_stop(node)
        except ExternalShutdownException:
            pass
        except Exception:  # noqa: B902 - the context shut down under the executor or a callback
            # rclpy's handler shuts the context down at once; ours may run a little later, and
            # an executor caught between its ok() check and its wait set raises RCLError
            # ('the given context is not valid', seen in test_signals) instead of
            # ExternalShutdownException.
            if not (stop_requested() or not rclpy.ok()):
                raise
    finally:
        try:
            _hang_if_asked()
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            _ignore_signals()


def _run(module: str) -> None:
    """Install the handlers, then import the node's module and run its main()."""
    install_signal_handlers()
    importlib.import_module(f'auv_fault_recovery.{module}').main()


def mock_vehicle_node() -> None:
    """Run the mock vehicle as a console script, its signal handlers before its imports."""
    _run('mock_vehicle_node')


def fault_monitor_node() -> None:
    """Run the fault monitor as a console script, its signal handlers before its imports."""
    _run('fault_monitor_node')


def recovery_node() -> None:
    """Run the recovery node as a console script, its signal handlers before its imports."""
    _run('recovery_node')
