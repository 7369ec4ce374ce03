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
The vehicle model: dynamics, vehicle files, faults, the policy basis and uncertainty.

The face of auv_fault_recovery.core.model: its public names, each from the module named
beside it, imported on first use (core/_lazy.py).
"""

from auv_fault_recovery.core._lazy import lazy_face

__getattr__, __dir__, __all__ = lazy_face(__name__, {
    'dynamics': ('dynamics',),
    'vehicle': ('VehicleConfig', 'ThrusterSpec', 'DepthHold', 'AttitudeHold', 'THRUSTER_GROUPS',
                'vehicle_config_from_dict', 'load_vehicle_config', 'default_vehicle_config_path',
                'load_default_vehicle'),
    'faults': ('FAULT_KINDS', 'FaultState', 'describe_faults'),
    'policy': ('FourierBasis',),
    'uncertainty': ('ModelPerturbation', 'UncertaintyModel', 'perturbed_vehicle'),
    'validation': ('validation',),
})
