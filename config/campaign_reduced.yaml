# The reduced matrix of `make bench` (bench/bench_scenarios.py without --full), for each bundled
# vehicle: every scenario class of issue #10 (fault type x start x condition, 16 classes) with
# two thrusters, one goal and one seed: 4 faults x 2 thrusters x 2 starts x 1 goal x 2
# conditions = 32 scenarios per vehicle (all feasible: one failed thruster leaves the plane
# steerable), x the 7 methods below: 448 flights. The Girona 500: surge_port and sway (the goal
# abeam needs the sway thruster and a turn, so both matter); the BlueROV2 Heavy (issue #29):
# one horizontal (h_front_starboard) and one vertical thruster (v_front_starboard: three
# verticals left must still hold depth and level it). The other horizontal kind (a rear one,
# pushing forwards) is in config/campaign_default.yaml.
# Meant for 30 minutes on this 2-core machine with 2 workers (bench_scenarios prints BENCH
# scenarios_wall_s; doc/results.md has the measured ones): if it runs longer, drop a
# condition-independent axis here, not a scenario class.
description: "Reduced #10 matrix for make bench, both bundled vehicles"
flight: auv_fault_recovery.core.recovery.closed_loop:fly_method
# The issue's methods, the paper's pipeline and the package's refined variant of it (#28), the
# NMPC peer.
methods: [none, reallocation, top1, paper, paper_refined, recovery, mpc]
faults:
  - {type: dead}
  - {type: partial, value: 0.5}
  - {type: stuck, value: 0.3}
  - {type: inverted}
vehicles:
  - {vehicle: girona500.yaml, thrusters: [surge_port, sway]}
  - {vehicle: bluerov2_heavy.yaml, thrusters: [h_front_starboard, v_front_starboard]}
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
