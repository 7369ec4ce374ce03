# Parameters of recovery_node (ros2 run auv_fault_recovery recovery_node --ros-args
# --params-file config/recovery.yaml). Defaults as in the node; the source of each number:
# [paper] Jamali et al., OCEANS 2014; [ICRA14] Ahmadzadeh et al., ICRA 2014 (DE settings);
# [ours] chosen and measured here, see README "How it maps to the paper".
# Keyed `/**`: applies to the node whatever its namespace and name (`-r __ns:=/auv1`, launch's
# namespace argument); a bare node name would apply only at the root.
/**:
  ros__parameters:
    # On the mock vehicle's clock (remap /clock to <namespace>/clock under a namespace); false
    # with a real vehicle on wall time. The node warns once when odometry stamps disagree.
    use_sim_time: true
    vehicle_config: ''          # empty: the bundled config/girona500.yaml
    world_frame: 'world_ned'    # NED: odometry, recovery/path, goals as they are (read-only)
    world_enu_frame: 'map'      # ENU twin, same origin: goals converted to NED (read-only)
    alpha: 0.5                  # eq. (6) trade-off, [paper] sweeps 0..1
    n_top: 5                    # candidates analysed [paper]
    noise_runs: 30              # noisy runs per candidate [paper]
    noise_std: 0.05             # command noise sigma [ours]: the paper does not state it; why: planner.py
    tolerance_m: 0.02           # epsilon [paper]
    near_m: 0.2                 # the predecessors' success radius [ICRA14]
    max_tilt_deg: 25.0          # selectable candidates tilt less [ours], why: planner.py
    horizon_s: 60.0             # T [ICRA14]
    dt_s: 0.1                   # planning step [ours]; within 1 % of dt/10 (test_rollout.py)
    velocity_weight: 50.0       # w of eq. (2) [ours], see core/sim/rollout.py
    fourier_order: 3            # third-order Fourier basis, 8 parameters per thruster [paper]
    population_factor: 1.0      # NP = D per island [ours], see core/planning/search.py
    mutation_min: 0.8           # F dithered in [0.8, 0.9] [ICRA14]
    mutation_max: 0.9
    crossover: 0.95             # CR in [0.9, 1] [ICRA14]
    max_generations: 600        # [ours], see bench/bench_recovery.py
    deadline_s: 0.8             # search wall-clock budget [ours]
    start_margin_s: 0.2         # plan starts deadline_s + this after the fault [ours]
    min_separation_m: 0.1       # distinct candidates [ours], see core/planning/planner.py
    covariance_metric: product  # eq. (4) [paper]
    seed: 0
    threads: 1                  # leave a core to the executor and DDS (see the node's docs)
    replan_period_s: 0.0        # 0 = the paper's single open-loop plan; 5.0 in bench_replan.py
    replan_deviation_m: 0.1     # [ours] half the 0.2 m success radius; 0 = off (paper)
    replan_end_error_m: 0.1     # [ours] refine a plan predicted to miss by more; 0 = off (paper)
    min_replan_horizon_s: 10.0  # [ours]
    warm_start: true
    plan_library_size: 50
    control_rate_hz: 20.0       # setpoint rate [ours]: 2 per plan step
    status_rate_hz: 5.0
