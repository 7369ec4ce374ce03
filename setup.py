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

"""Packaging for the auv_fault_recovery ament_python package."""

from glob import glob

from setuptools import find_packages
from setuptools import setup

package_name = 'auv_fault_recovery'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='auv_fault_recovery maintainers',
    maintainer_email='maintainer@example.com',
    description='Thruster-fault recovery for an AUV (Girona 500).',
    license='Apache-2.0',
    python_requires='>=3.11',
    entry_points={
        'console_scripts': [
            # node_main's entry functions install the signal handlers before the heavy
            # imports, so a Ctrl-C during start-up exits 0 (test_signals.py).
            'fault_monitor_node = auv_fault_recovery.node_main:fault_monitor_node',
            'recovery_node = auv_fault_recovery.node_main:recovery_node',
            'mock_vehicle_node = auv_fault_recovery.node_main:mock_vehicle_node',
            'recovery_demo = auv_fault_recovery.demo:main',
            'recovery_campaign = auv_fault_recovery.campaign.cli:main',
        ],
    },
)
