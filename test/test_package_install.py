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

"""The package is installed where ROS tools look: ament index, share files, console scripts."""

import importlib.metadata
import os
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
import pytest
from repo_paths import console_script

SCRIPTS = ['mock_vehicle_node', 'fault_monitor_node', 'recovery_node', 'recovery_demo',
           'recovery_campaign']


def test_share_directory() -> None:
    share = Path(get_package_share_directory('auv_fault_recovery'))
    assert (share / 'package.xml').is_file()
    assert (share / 'launch' / 'recovery_demo.launch.py').is_file()


@pytest.mark.parametrize('name', SCRIPTS)
def test_console_script(name: str) -> None:
    # Installed executable, and its entry point resolves to a callable of this package.
    assert os.access(console_script(name), os.X_OK)
    [entry] = [e for e in importlib.metadata.entry_points(group='console_scripts')
               if e.name == name]
    assert entry.value.startswith('auv_fault_recovery.') and callable(entry.load())
