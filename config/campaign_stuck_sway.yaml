# The stuck-sway cell of the default matrix (config/campaign_default.yaml): the sway thruster
# stuck at 30 % forward, both starts, the three goals, both conditions, the three seeds = 36
# scenarios per method. Issue #28 names it: no other thruster opposes the stuck sway force, so
# the vehicle cannot stop and the recovery's headline depends on reaching the goal at T here.
# Flown by `python bench/bench_scenarios.py --config config/campaign_stuck_sway.yaml`.
description: "The stuck-sway cell of issue #10's matrix (issue #28)"
flight: auv_fault_recovery.core.recovery.closed_loop:fly_method
methods: [recovery, mpc]
faults:
  - {type: stuck, value: 0.3}          # rotor stuck at 30 % forward
thrusters: [sway]
starts: [cruising, rest]
goals:                                 # m NED from the start (0, 0, 5) heading north
  - [3.0, 0.0]
  - [0.0, 3.0]
  - [-2.0, 4.0]
conditions:
  nominal: {}
  mismatch: {damping_scale: 0.8, thrust_scale: 0.8, current_ned: [0.0, 0.05, 0.0]}
variants:
  default: {}
seeds: 3
scenario:
  duration_s: 60.0
  command_noise_std: 0.02
  detection_latency_s: 0.25
