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
What the vehicle does when the thrusters left cannot steer it to the goal (issue #30).

The `infeasible_action` parameter: surface (the default: the vertical thrusters left take the
vehicle up, the depth hold's reference rising at surface_rate_mps to the surface, where a
vehicle that cannot navigate can be seen and recovered; a slow ascent keeps it level), hold_depth
(the depth it had, for a vehicle under ice or a ship, or a tethered one the operator pulls in),
stop (zero thrust everywhere: what the recovery did before). With no vertical thruster left,
surface and hold_depth cannot be flown: zero thrust, and the status says so.
"""

from dataclasses import dataclass
import math
from typing import TYPE_CHECKING

from auv_fault_recovery.core.model import FaultState, VehicleConfig
from auv_fault_recovery.core.planning import planar_infeasibility
from auv_fault_recovery.core.recovery.recovery_parameters import InfeasibleAction
from auv_fault_recovery.core.sim import hold_commands
import numpy as np

if TYPE_CHECKING:
    from auv_fault_recovery.core.recovery.executive_settings import ExecutiveSettings


def unsteerable_reason(vehicle: VehicleConfig, faults: FaultState) -> str | None:
    """Return why the controllable horizontal thrusters cannot steer, or None if they can."""
    controllable = faults.controllable()
    return planar_infeasibility(vehicle, [j for j in vehicle.indices_in_group('horizontal')
                                          if controllable[j]])


@dataclass
class Fallback:
    """The fallback flown from `since_s` on, by the fault set and the depth at that moment."""

    vehicle: VehicleConfig
    faults: FaultState
    settings: 'ExecutiveSettings'     # its infeasible_action and surface_rate_mps
    since_s: float
    depth_m: float            # NaN when no odometry had come yet: the first one's

    @property
    def action(self) -> InfeasibleAction:
        """Return what it does (the infeasible_action parameter)."""
        return self.settings.infeasible_action

    @property
    def surface_rate_mps(self) -> float:
        """Return the ascent rate of `surface`, m/s."""
        return self.settings.surface_rate_mps

    @property
    def vertical_left(self) -> list:
        """Return the controllable vertical thrusters."""
        controllable = self.faults.controllable()
        return [j for j in self.vehicle.indices_in_group('vertical') if controllable[j]]

    def describe(self) -> str:
        """Return what the fallback does, for the status's reason."""
        action = self.action
        if action == InfeasibleAction.STOP:
            doing = 'stopped: zero thrust'
        elif not self.vertical_left:
            doing = (f'{action} impossible, no vertical thruster is left: zero thrust (the '
                     f'vehicle rises only by its own buoyancy)')
        elif action == InfeasibleAction.SURFACE:
            doing = f'surfacing at {self.surface_rate_mps:g} m/s'
        else:
            doing = f'holding depth {self.depth_m:.2f} m'
        return f'fallback ({action}): {doing}'

    def command(self, now: float, state: np.ndarray) -> np.ndarray:
        """Return the fallback's command: the depth hold at its reference, or zero thrust."""
        if self.action == InfeasibleAction.STOP:
            return np.zeros(self.vehicle.thruster_count)
        if not math.isfinite(self.depth_m):
            self.depth_m = float(state[2])
        depth = self.depth_m
        if self.action == InfeasibleAction.SURFACE:
            # NED: z is the depth, positive down; the reference rises to 0 and stays there.
            depth = max(0.0, depth - self.surface_rate_mps * max(0.0, now - self.since_s))
        return hold_commands(self.vehicle, self.faults, state, depth)
