# Issue #30's double-fault classes on the BlueROV2 Heavy (bench/bench_double_faults.py flies
# them after the Girona's config/campaign_double_faults.yaml): two horizontal thrusters failing
# in the same step; a horizontal and a vertical one together; a second failure 20 s into the
# recovery; and three horizontal thrusters lost (the third 20 s in), which leaves one vectored
# thruster: the plane unsteerable, counted apart. Each crossed with two horizontal thrusters (a
# further fault on the thruster that fails first is skipped), both starts, the goal abeam,
# nominal and mismatched water.
description: "Double faults, BlueROV2 Heavy (issue #30)"
flight: auv_fault_recovery.core.recovery.closed_loop:fly_method
vehicle: bluerov2_heavy.yaml
methods: [reallocation, recovery]
faults:
  - {type: dead, also: [{thruster: h_rear_port, type: partial, value: 0.5}]}
  - {type: dead, also: [{thruster: v_front_starboard, type: dead}]}
  - {type: partial, value: 0.5,
     also: [{thruster: h_rear_starboard, type: partial, value: 0.5, delay_s: 20.0}]}
  - {type: dead, also: [{thruster: h_rear_port, type: dead},
                        {thruster: h_rear_starboard, type: dead, delay_s: 20.0}]}
thrusters: [h_front_starboard, h_front_port]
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
