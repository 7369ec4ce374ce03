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
Keep ROS 2 traffic of tests and demos on this machine, in a domain of their own.

Nothing here imports rclpy, so it can run before rclpy reads the environment.
"""

from collections.abc import Iterator
import contextlib
import fcntl
import os
from pathlib import Path
import sys
import tempfile

LOCALHOST_ENV = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
"""Fast DDS discovery stays on loopback with this set (checked with a packet capture)."""

_LOCK_DIR = Path(tempfile.gettempdir()) / 'auv_fault_recovery_domains'


def use_localhost_only() -> None:
    """Set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST in os.environ (children inherit it)."""
    os.environ.update(LOCALHOST_ENV)


def use_venv_ament_index() -> None:
    """
    Point an unset AMENT_PREFIX_PATH at this interpreter's prefix if it holds an ament index.

    On the pip/venv path the ROS wheels (and this package) keep their ament resource index under
    <venv>/share/ament_index, but nothing sets AMENT_PREFIX_PATH, which ament_index_python needs.
    A sourced ROS install sets it, and it is then left alone.
    """
    if not os.environ.get('AMENT_PREFIX_PATH'):
        if (Path(sys.prefix) / 'share' / 'ament_index').is_dir():
            os.environ['AMENT_PREFIX_PATH'] = sys.prefix


@contextlib.contextmanager
def _locked_domain_id() -> Iterator[int]:
    """Hold an fcntl lock on a per-id file under /tmp; fallback without domain_coordinator."""
    _LOCK_DIR.mkdir(exist_ok=True)
    for domain_id in range(1, 101):
        with open(_LOCK_DIR / f'{domain_id}.lock', 'w') as lock_file:
            try:
                fcntl.flock(lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                continue
            yield domain_id
            return
    raise RuntimeError('no free ROS_DOMAIN_ID in 1..100')


def claim_domain_id() -> contextlib.AbstractContextManager[int]:
    """
    Reserve a ROS_DOMAIN_ID in 1..100 that no concurrent user of this function holds.

    domain_coordinator (a ROS 2 test package) binds one port per id for as long as the context
    is held; without it, an fcntl lock file per id does the same.
    """
    try:
        import domain_coordinator
    except ImportError:
        return _locked_domain_id()
    return domain_coordinator.domain_id()


@contextlib.contextmanager
def isolated_ros_env(keep_existing: bool = False) -> Iterator[int]:
    """
    Export LOCALHOST discovery and a claimed ROS_DOMAIN_ID while the context is held.

    Also sets AMENT_PREFIX_PATH on the venv path (see use_venv_ament_index).
    With keep_existing, a non-zero ROS_DOMAIN_ID already in the environment is used as it is.
    """
    use_localhost_only()
    use_venv_ament_index()
    previous = os.environ.get('ROS_DOMAIN_ID')
    if keep_existing and previous not in (None, '', '0'):
        yield int(previous)
        return
    # Leave the claim through ExitStack.close(), never by throwing into domain_coordinator's
    # generator: it swallows an OSError raised in the body and then fails to stop.
    with contextlib.ExitStack() as claim:
        domain_id = claim.enter_context(claim_domain_id())
        os.environ['ROS_DOMAIN_ID'] = str(domain_id)
        try:
            yield domain_id
        finally:
            if previous is None:
                os.environ.pop('ROS_DOMAIN_ID', None)
            else:
                os.environ['ROS_DOMAIN_ID'] = previous
            claim.close()
