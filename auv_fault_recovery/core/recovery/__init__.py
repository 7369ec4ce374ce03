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
The recovery lifecycle: the executive, its events, plans, settings and flights.

The face of auv_fault_recovery.core.recovery: its public names, each from the module named
beside it, imported on first use (core/_lazy.py).
"""

from auv_fault_recovery.core._lazy import lazy_face

__getattr__, __dir__, __all__ = lazy_face(__name__, {
    'events': ('Mode', 'LogLevel', 'LogEvent', 'StatusChanged', 'PlanAdopted', 'Event'),
    'plans': ('PlanKind', 'ActivePlan', 'PlanRequest', 'predict_flight', 'predict_hold',
              'run_request', 'same_failed_thrusters'),
    'executive_settings': ('ExecutiveSettings', 'choose_strategy', 'select_top1',
                           'SEARCH_FREE_STRATEGIES', 'nmpc_installed'),
    'executive': ('RecoveryExecutive', 'CURRENT_TRUST_STD'),
    'fallback': ('Fallback', 'unsteerable_reason'),
    'recovery_parameters': ('PARAMETERS', 'STRATEGIES', 'StrategyChoice', 'check_parameters',
                            'coerce_value', 'default_values', 'with_overrides',
                            'InfeasibleAction', 'INFEASIBLE_ACTIONS'),
    'closed_loop': ('FlightScenario', 'FlightResult', 'fly_method', 'fly_trajectory',
                    'method_values', 'measured_state', 'SENSOR_NOISE', 'DETECTIONS', 'METHODS',
                    'FAULT_TYPES', 'STARTS', 'CRUISE_S'),
})
