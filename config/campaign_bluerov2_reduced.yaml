# The reduced matrix of the BlueROV2 Heavy (issue #29 item 7): every fault type on one
# horizontal (h_front_starboard) and one vertical (v_front_starboard) thruster, from rest and
# cruising, the goal 3 m abeam, nominal and mismatched water, seed 0: 32 scenarios, the recovery
# and re-allocation (the other methods come with the vehicle's whole matrix). Flown by
# `python bench/bench_scenarios.py --config config/campaign_bluerov2_reduced.yaml`.
description: "Reduced matrix, BlueROV2 Heavy"
flight: auv_fault_recovery.core.recovery.closed_loop:fly_method
vehicle: bluerov2_heavy.yaml
methods: [reallocation, recovery]
faults:
  - {type: dead}
  - {type: partial, value: 0.5}
  - {type: stuck, value: 0.3}
  - {type: inverted}
thrusters: [h_front_starboard, v_front_starboard]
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
