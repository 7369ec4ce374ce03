# Issue #30's double-fault classes, flown by `make bench` (bench/bench_double_faults.py): two
# horizontal thrusters failing in the same step; a horizontal and a vertical one together; a
# second failure 20 s into the recovery; and a second failure that leaves the plane
# unsteerable (counted apart: the recovery must report it infeasible, with the lost
# directions, and fly its fallback). Each crossed with both surge thrusters (a further fault
# on the thruster that fails first is skipped), both starts, the goal abeam (it needs the
# sway thruster and a turn), nominal and mismatched water: 28 scenarios.
description: "Double faults (issue #30)"
flight: auv_fault_recovery.core.recovery.closed_loop:fly_method
methods: [reallocation, recovery]
faults:
  - {type: dead, also: [{thruster: sway, type: partial, value: 0.5}]}
  - {type: dead, also: [{thruster: heave_bow, type: dead}]}
  - {type: partial, value: 0.5,
     also: [{thruster: surge_starboard, type: partial, value: 0.5, delay_s: 20.0}]}
  - {type: dead, also: [{thruster: sway, type: dead, delay_s: 20.0}]}     # infeasible then
thrusters: [surge_port, surge_starboard]
starts: [cruising, rest]
goals:
  - [0.0, 3.0]                         # 3 m abeam (starboard)
conditions:
  nominal: {}
  mismatch: {damping_scale: 0.8, thrust_scale: 0.8, current_ned: [0.0, 0.05, 0.0]}
variants:
  default: {}
seeds: [0]
scenario:
  duration_s: 60.0
  command_noise_std: 0.02
  detection_latency_s: 0.25
