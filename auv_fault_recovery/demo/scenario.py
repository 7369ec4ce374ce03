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
The demo's command line and scenario: the options, the mission, each node's parameters.

Default scenario (the paper's): the vehicle starts at (0, 0, 5) m NED heading north; the goal is
(5, 0) m at the same depth. The goal is sent once the clock runs steadily (mission time 0); the
nominal controller cruises at 0.5 m/s, and at mission time 4.5 s (sim), about 3.0 m short of the
goal, surge_port (thruster 0) goes dead.

Several faults (#30): each --add-fault THRUSTER:KIND[:VALUE][@SECONDS] is one more, from SECONDS
of mission time (default --fault-time). With --add-fault the single fault of --thruster,
--fault and --fault-value is injected only when one of them is given (then it is one more
fault, at --fault-time); without, it is the fault, as before. A thruster fails once: naming it
twice is a usage error. args.faults is the list (fault_injection.InjectedFault, start_s in
mission time).
"""

import argparse
import math
import os
from pathlib import Path
import time

from auv_fault_recovery import fault_injection

START = (0.0, 0.0, 5.0)                 # m, world NED: the origin at 5 m depth, heading north
DEFAULT_GOAL = (5.0, 0.0)               # m north, east: 3.0 m left at the default fault time
DEFAULT_FAULT_TIME_S = 4.5              # mission (sim) time of the fault
DEFAULT_RTF = 4.0                       # sim s per wall s: reliable on 2 busy cores
FAULT_TYPES = fault_injection.KINDS
# The exit codes (the epilog and doc/demo.md say them too).
EXIT_REACHED = 0                        # the vehicle ended within the tolerance of the goal
EXIT_MISSED = 1                         # it did not, or the run failed
EXIT_USAGE = 2                          # a usage error (argparse's own code)
EXIT_INFEASIBLE = 3                     # the fault set left it unsteerable: the fallback flew
EPILOG = f"""\
Several faults: --add-fault surge_port:dead --add-fault sway:partial:0.5@9 (THRUSTER by name or
index; VALUE for partial, the efficiency in [0, 1], and stuck, the command; SECONDS after the
goal is sent, default --fault-time). With --add-fault, --thruster/--fault/--fault-value add their
fault only when given. make demo ARGS='--goal 4 1 --alpha 0.25' passes options through make.

exit codes (the RESULT line, always the last printed, says which):
  {EXIT_REACHED}  the vehicle reached the goal
  {EXIT_MISSED}  it did not, or the run failed
  {EXIT_USAGE}  a usage error
  {EXIT_INFEASIBLE}  the fault set left it unsteerable: the recovery node flew its fallback
     (infeasible_action, default surface); RESULT says infeasible=true fallback=<action>"""


class _SingleFault(argparse.Action):
    """Store the option's value and note that the single fault was asked for."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, values)
        namespace.single_fault_given = True


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """The defaults after each option, the epilog as written (its lines and its list)."""


def build_parser() -> argparse.ArgumentParser:
    """Return the demo's argument parser (`recovery_demo --help`)."""
    parser = argparse.ArgumentParser(
        prog='recovery_demo',
        description='Closed-loop thruster-fault recovery demo on loopback ROS 2: nominal drive '
                    'toward the goal, a thruster fault, detection, planning, recovery, report.',
        epilog=EPILOG, formatter_class=_Formatter)
    parser.set_defaults(single_fault_given=False)
    parser.add_argument('--vehicle', default=None, metavar='FILE',
                        help='vehicle file of the three nodes (vehicle_config) and of the '
                        'thrusters named here (default: the bundled Girona 500; e.g. '
                        'config/bluerov2_heavy.yaml)')
    parser.add_argument('--thruster', default='0', action=_SingleFault,
                        help='failing thruster: index or name (0 surge_port, 1 surge_starboard, '
                             '2 heave_bow, 3 heave_stern, 4 sway)')
    parser.add_argument('--fault', default='dead', choices=FAULT_TYPES, action=_SingleFault,
                        help='fault type')
    parser.add_argument('--fault-value', type=float, default=0.0, action=_SingleFault,
                        help='partial: remaining efficiency in [0, 1]; stuck: the command')
    parser.add_argument('--fault-time', type=float, default=DEFAULT_FAULT_TIME_S,
                        help='sim seconds after the goal is sent at which the thruster fails '
                             '(and each --add-fault without @SECONDS)')
    parser.add_argument('--add-fault', action='append', default=[],
                        metavar='THRUSTER:KIND[:VALUE][@SECONDS]',
                        help='one more fault (repeatable), e.g. sway:partial:0.5@9; see below')
    parser.add_argument('--goal', type=float, nargs=2, default=list(DEFAULT_GOAL),
                        metavar=('X', 'Y'),
                        help='goal north, east in m (world NED; start at the origin, depth '
                             f'{START[2]:g} m)')
    parser.add_argument('--alpha', type=float, default=None,
                        help="eq. (6) weight of R against C (default: the node's, 0.5)")
    parser.add_argument('--deadline', type=float, default=None,
                        help="recovery_node deadline_s, the search's wall-clock budget "
                             "(default: the node's, 0.8 s)")
    parser.add_argument('--seed', type=int, default=0,
                        help='seed of the search, the robustness noise and the mock vehicle')
    parser.add_argument('--noise', type=float, default=None,
                        help="mock vehicle command noise sigma (default: the node's, 0.02)")
    parser.add_argument('--planner-noise', type=float, default=None,
                        help='noise_std of the noisy runs of the recovery node (default: '
                             "the node's, 0.05)")
    parser.add_argument('--rtf', type=float, default=DEFAULT_RTF,
                        help='real-time factor of the mock vehicle (sim s per wall s)')
    parser.add_argument('--output', type=Path, default=None,
                        help='report folder (default results/demo-<date>-<time>)')
    parser.add_argument('--no-report', action='store_true',
                        help='skip the figures and the comparison (results.json is written)')
    parser.add_argument('--timeout', type=float, default=None,
                        help='wall-clock limit of the run after start-up, s (default: 3 x the '
                             'expected duration + 60)')
    parser.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1),
                        help="processes for the comparison's closed-loop runs")
    parser.add_argument('--mpc-runs', type=int, default=0,
                        help='comparison row (f): fly the NMPC (core/control/mpc.py) through this '
                             'many '
                             'of the noise sequences (about 30 s of CPU each)')
    parser.add_argument('--recovery-param', action='append', default=[], metavar='NAME=VALUE',
                        help='extra recovery_node parameter (repeatable), e.g. deadline_s=1.5')
    parser.add_argument('--mock-param', action='append', default=[], metavar='NAME=VALUE',
                        help='extra mock_vehicle_node parameter (repeatable), e.g. '
                             'damping_scale=1.2')
    parser.add_argument('--monitor-param', action='append', default=[], metavar='NAME=VALUE',
                        help='extra fault_monitor_node parameter (repeatable)')
    return parser


def parse_args(argv: list[str] | None, thruster_names: tuple,
               command_limits: tuple | None = None) -> argparse.Namespace:
    """
    Parse and check the options; the thruster becomes an index (args.thruster_index).

    args.faults: the faults to inject (module docstring). command_limits: the thrusters'
    (minimum, maximum) commands, to check a stuck command (None: [-1, 1]).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.thruster in thruster_names:
        args.thruster_index = thruster_names.index(args.thruster)
    else:
        try:
            args.thruster_index = int(args.thruster)
        except ValueError:
            parser.error(f'--thruster must be an index or one of {thruster_names}')
        if not 0 <= args.thruster_index < len(thruster_names):
            parser.error(f'--thruster must be in 0..{len(thruster_names) - 1}')
    if args.fault == 'partial' and not 0.0 <= args.fault_value <= 1.0:
        parser.error('--fault partial needs --fault-value in [0, 1]')
    if not (args.fault_time > 0.0 and math.isfinite(args.fault_time)):
        parser.error('--fault-time must be > 0')
    args.faults = _faults(parser, args, thruster_names, command_limits)
    if not all(math.isfinite(v) for v in args.goal):
        parser.error('--goal must be finite')
    if args.alpha is not None and not 0.0 <= args.alpha <= 1.0:
        parser.error('--alpha must be in [0, 1]')
    if args.deadline is not None and not 0.05 <= args.deadline <= 600.0:
        parser.error('--deadline must be in [0.05, 600] s')
    if not 0.01 <= args.rtf <= 100.0:
        parser.error('--rtf must be in [0.01, 100]')
    for name in ('noise', 'planner_noise'):
        value = getattr(args, name)
        if value is not None and not (0.0 <= value <= 1.0):
            parser.error(f'--{name.replace("_", "-")} must be in [0, 1]')
    if args.jobs < 1:
        parser.error('--jobs must be >= 1')
    if args.mpc_runs < 0:
        parser.error('--mpc-runs must be >= 0')
    for option in ('recovery_param', 'mock_param', 'monitor_param'):
        for item in getattr(args, option):
            if '=' not in item or not item.split('=', 1)[0]:
                parser.error(f'--{option.replace("_", "-")} takes NAME=VALUE, got {item!r}')
    return args


def _faults(parser: argparse.ArgumentParser, args: argparse.Namespace, names: tuple,
            command_limits: tuple | None) -> list:
    """Return the faults the options ask for; a usage error (parser.error) says what is wrong."""
    single = fault_injection.InjectedFault(args.thruster_index, args.fault,
                                           float(args.fault_value), float(args.fault_time))
    faults = [single] if args.single_fault_given or not args.add_fault else []
    try:
        if faults:
            fault_injection.check_fault(single, names, command_limits, '--fault-value')
    except ValueError as error:
        parser.error(str(error))
    try:
        for spec in args.add_fault:
            faults.append(fault_injection.parse_spec(spec, names, args.fault_time,
                                                     command_limits))
        fault_injection.check_distinct(faults, names)
    except ValueError as error:
        parser.error(f'--add-fault: {error}')
    return faults


def _float(value: float) -> str:
    """Return a ROS -p value that parses as a double (never as an integer)."""
    return repr(float(value))


def node_arguments(args: argparse.Namespace) -> dict:
    """Return the --ros-args parameter list of each node for these options."""
    mock = {'real_time_factor': _float(args.rtf), 'initial_x': _float(START[0]),
            'initial_y': _float(START[1]), 'initial_z': _float(START[2]),
            'seed': str(args.seed)}
    if args.noise is not None:
        mock['command_noise_std'] = _float(args.noise)
    recovery = {'use_sim_time': 'true', 'seed': str(args.seed)}
    if args.deadline is not None:
        recovery['deadline_s'] = _float(args.deadline)
    if args.alpha is not None:
        recovery['alpha'] = _float(args.alpha)
    if args.planner_noise is not None:
        recovery['noise_std'] = _float(args.planner_noise)
    monitor = {'use_sim_time': 'true'}
    if args.vehicle is not None:
        for target in (mock, recovery, monitor):
            target['vehicle_config'] = str(Path(args.vehicle).resolve())
    for target, extra in ((mock, args.mock_param), (recovery, args.recovery_param),
                          (monitor, args.monitor_param)):
        for item in extra:
            name, value = item.split('=', 1)
            target[name.strip()] = value.strip()
    return {'mock_vehicle_node': mock, 'recovery_node': recovery, 'fault_monitor_node': monitor}


def default_output() -> Path:
    """Return results/demo-<date>-<time> under the current directory."""
    return Path('results') / time.strftime('demo-%Y%m%d-%H%M%S')
