# Recovery campaign: issue #10's scenario matrix (recovery_campaign's default; bench_scenarios
# --full), for each bundled vehicle (issue #29 item 7). The Girona 500: 8 faults (4 single, 4
# of issue #30's double faults) x 3 thrusters x 2 starts x 3 goals x 2 conditions; the
# BlueROV2 Heavy: the same 4 single faults and its own 4 double faults (named by its
# thrusters) on a front and a rear horizontal thruster (the two kinds: the front ones push
# backwards, the rear ones forwards) and a vertical one. Times the seeds and the methods (all of
# the flight's, core/recovery/closed_loop.py METHODS: none, pinv, reallocation, tracking, top1,
# paper, paper_refined, recovery, mpc, first_plan). The grammar is in
# auv_fault_recovery/campaign/grid.py.
description: "Issue #10's scenario matrix"
flight: auv_fault_recovery.core.recovery.closed_loop:fly_method
methods: all
faults:
  - {type: dead}
  - {type: partial, value: 0.5}        # half thrust left
  - {type: stuck, value: 0.3}          # rotor stuck at 30 % forward
  - {type: inverted}
  # Issue #30's double faults (config/campaign_double_faults.yaml says what each is): classes of
  # their own ('double ...', 'later ...'); a further fault on the thruster that fails first is
  # skipped, and the sets that leave the plane unsteerable are counted apart.
  - {type: dead, also: [{thruster: sway, type: partial, value: 0.5}]}
  - {type: dead, also: [{thruster: heave_bow, type: dead}]}
  - {type: partial, value: 0.5,
     also: [{thruster: surge_starboard, type: partial, value: 0.5, delay_s: 20.0}]}
  - {type: dead, also: [{thruster: sway, type: dead, delay_s: 20.0}]}
vehicles:
  - {vehicle: girona500.yaml, thrusters: [surge_port, surge_starboard, sway]}
  # config/campaign_double_faults_bluerov2.yaml says what each double fault is.
  - vehicle: bluerov2_heavy.yaml
    thrusters: [h_front_starboard, h_rear_starboard, v_front_starboard]
    faults:
      - {type: dead}
      - {type: partial, value: 0.5}
      - {type: stuck, value: 0.3}
      - {type: inverted}
      - {type: dead, also: [{thruster: h_rear_port, type: partial, value: 0.5}]}
      - {type: dead, also: [{thruster: v_rear_port, type: dead}]}
      - {type: partial, value: 0.5,
         also: [{thruster: h_front_port, type: partial, value: 0.5, delay_s: 20.0}]}
      - {type: dead, also: [{thruster: h_rear_port, type: dead},
                            {thruster: h_front_port, type: dead, delay_s: 20.0}]}
starts: [cruising, rest]               # cruising: nominal control toward the goal first
goals:                                 # m NED from the start (0, 0, 5) heading north
  - [3.0, 0.0]                         # 3 m ahead
  - [0.0, 3.0]                         # 3 m abeam (starboard)
  - [-2.0, 4.0]
conditions:
  nominal: {}
  # The mismatch of bench_replan and the issue: the onboard model knows neither.
  mismatch: {damping_scale: 0.8, thrust_scale: 0.8, current_ned: [0.0, 0.05, 0.0]}
variants:
  default: {}                          # the recovery node's defaults
seeds: 3
scenario:
  duration_s: 60.0                     # the plan horizon of the node (horizon_s)
  command_noise_std: 0.02              # the mock vehicle's default
  detection_latency_s: 0.25            # bench_fdi's p95 isolation latency, 0.251 s
