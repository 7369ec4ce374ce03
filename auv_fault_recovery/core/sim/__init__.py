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
The rollouts: set-up, the batched compiled kernel, its scalar reference, eq. (2) costs.

The face of auv_fault_recovery.core.sim: its public names, each from the module named
beside it, imported on first use (core/_lazy.py).
"""

from auv_fault_recovery.core._lazy import lazy_face

__getattr__, __dir__, __all__ = lazy_face(__name__, {
    'rollout_setup': ('ROLE_DRIVEN', 'ROLE_DEPTH_HOLD', 'ROLE_IDLE', 'initial_state',
                      'RolloutSetup', 'RolloutResult'),
    'rollout': ('rollout', 'horizontal_velocity', 'horizontal_rank', 'thruster_forces',
                'saturate', 'simulate_step', 'depth_hold_law', 'depth_hold_command',
                'hold_commands', 'run_model', 'reference_rollout', 'loop_rollout',
                'command_noise', 'batched_rollout'),
    'compiled_step': ('CompiledStep',),
    'evaluation': ('rollout_costs',),
    'vertical_hold': ('tilt_and_depth_error', 'vertical_hold_limits'),
})
