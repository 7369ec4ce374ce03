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
The vehicle's depth and attitude in the demo: the odometry rows, trajectory.csv, tilt and depth.

The observer records every odometry message as one row (ODOMETRY_FIELDS): sim time s; the
position x, y, z (north, east, down, m, in the world frame); the body velocity u, v (forward,
starboard, m/s, FRD); the attitude roll, pitch, yaw (rad): the zyx Euler angles of the body FRD
frame in the NED world (core.model.dynamics.quaternion_to_euler of the unit quaternion that
conversions.odometry_to_pose_velocity reads), roll positive starboard down, pitch positive bow
up, yaw from north positive toward east. trajectory.csv has one row per odometry message
(TRAJECTORY_COLUMNS): sim_s, x_m, y_m first (as before), then z_m and the angles in degrees.

The tilt and the depth error (tilt_and_depth) are those the campaign flights report
(core/recovery/closed_loop.py attitude_figures: FlightResult.max_tilt_deg and
max_depth_error_m): from the first fault on, the largest |roll| or |pitch| in degrees and the
largest |z - z_ref| with z_ref the start depth (the depth the mission holds, the goal's). The
demo measures them on the odometry, i.e. with the mock vehicle's sensor noise on it
(orientation_noise_std, position_noise_std): a maximum over the samples reads a few sigma above
the truth (about 0.4 deg and 0.03 m at the defaults), where a campaign measures the true state.
"""

import math
from typing import Sequence

import numpy as np

ODOMETRY_FIELDS = ('sim_s', 'x', 'y', 'z', 'u', 'v', 'roll', 'pitch', 'yaw')
TRAJECTORY_COLUMNS = ('sim_s', 'x_m', 'y_m', 'z_m', 'roll_deg', 'pitch_deg', 'yaw_deg')
_ROLL = ODOMETRY_FIELDS.index('roll')


def odometry_row(msg) -> tuple:
    """
    Return an Odometry message as the observer records it (ODOMETRY_FIELDS).

    The pose is read in the frame the vehicle publishes it (the mock's world_frame, NED). A
    message conversions.odometry_to_pose_velocity refuses (a non-finite value, a quaternion
    not of unit length) keeps its position and velocity as sent, with NaN angles.
    """
    from auv_fault_recovery.conversions import odometry_to_pose_velocity
    from auv_fault_recovery.core.model import dynamics
    stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    try:
        position, quaternion, velocity = odometry_to_pose_velocity(msg, msg.header.frame_id)
    except ValueError:
        p, v = msg.pose.pose.position, msg.twist.twist.linear
        return (stamp, p.x, p.y, p.z, v.x, v.y, math.nan, math.nan, math.nan)
    roll, pitch, yaw = (float(a) for a in dynamics.quaternion_to_euler(quaternion))
    return (stamp, float(position[0]), float(position[1]), float(position[2]),
            float(velocity[0]), float(velocity[1]), roll, pitch, yaw)


def _angles_deg(row: Sequence[float]) -> tuple:
    """Return (roll, pitch, yaw) of a row in degrees; NaN for a row recorded without them."""
    if len(row) < len(ODOMETRY_FIELDS):
        return (math.nan,) * 3
    return tuple(math.degrees(float(a)) for a in row[_ROLL:_ROLL + 3])


def trajectory_rows(odometry: Sequence[Sequence[float]]) -> list:
    """Return trajectory.csv's rows (TRAJECTORY_COLUMNS) of the recorded odometry rows."""
    rows = []
    for row in odometry:
        z = float(row[3]) if len(row) > 3 else math.nan
        rows.append(dict(zip(TRAJECTORY_COLUMNS,
                             (float(row[0]), float(row[1]), float(row[2]), z) +
                             _angles_deg(row))))
    return rows


def tilt_and_depth(odometry: Sequence[Sequence[float]], from_s: float, z_ref: float,
                   to_s: float = math.inf) -> tuple:
    """
    Return (max tilt, deg; max depth error, m) of the odometry rows from from_s to to_s.

    Tilt: max over the rows of max(|roll|, |pitch|); depth error: max of |z - z_ref|; the
    rows of from_s - 1e-9 <= sim time <= to_s (closed_loop.attitude_figures' window, ended at
    the run's end), non-finite values left out; NaN when nothing is left.
    """
    window = [row for row in odometry if from_s - 1e-9 <= row[0] <= to_s]
    tilts = [max(abs(roll), abs(pitch)) for roll, pitch, _ in map(_angles_deg, window)]
    depths = [abs(float(row[3]) - z_ref) for row in window if len(row) > 3]
    return _finite_max(tilts), _finite_max(depths)


def _finite_max(values: Sequence[float]) -> float:
    finite = np.array([v for v in values if math.isfinite(v)], dtype=float)
    return float(finite.max()) if finite.size else math.nan
