# Parameters of mock_vehicle_node (use with --params-file; the values are the node's defaults).
# The vehicle model itself (mass, damping, thrusters) is config/girona500.yaml.
# Keyed `/**`: applies to the node whatever its namespace and name (`-r __ns:=/auv1`, launch's
# namespace argument); a bare node name would apply only at the root.
/**:
  ros__parameters:
    # Empty: the bundled config/girona500.yaml (core.vehicle.default_vehicle_config_path()).
    vehicle_config: ''
    # 50 sim steps per sim second: 5 steps per 0.1 s planning step of the core rollouts
    # (RolloutSetup.dt) and 10 per 0.2 s rotor time constant [UWSim], so the lag is resolved.
    rate_hz: 50.0
    # Sim seconds per wall second; 1.0 is real time (the fault-to-setpoint benchmark). About 25
    # is the most one core reaches at 50 Hz (a step costs ~0.7 ms, measured).
    real_time_factor: 1.0
    # The node is the clock source on `clock` (/clock at the root namespace, <namespace>/clock
    # under one); the other nodes run with use_sim_time: true, /clock remapped to it.
    publish_clock: true
    # Seed of the command and sensor noise (any value; fixed so runs repeat).
    seed: 0

    # Initial pose, world NED: the origin, heading north (the paper's runs start at the origin).
    initial_x: 0.0
    initial_y: 0.0
    initial_z: 0.0
    initial_yaw: 0.0
    # Frames (read-only; REP-105's marine names): the odometry pose in world_frame (NED), its twist
    # in body_frame (FRD); a goal in world_enu_frame (ENU, the same origin) is converted to NED.
    world_frame: 'world_ned'
    world_enu_frame: 'map'
    body_frame: 'base_link_frd'
    # Goal of the nominal controller, world NED, m; a `goal` message replaces it. Unset, it is
    # the initial position (hold station). For the closed loop publish the goal on `goal`
    # instead: the recovery node reads it there.
    # goal_x: 5.0
    # goal_y: 0.0
    # goal_z: 0.0

    # Setpoints older than this (sim time) give zero thrust: 5 periods of a 10 Hz control rate.
    setpoint_timeout_s: 0.5
    # Follow thruster_setpoints once they arrive; false hands control back to the nominal
    # controller (setpoints ignored), as an operator would once a fault is repaired.
    accept_setpoints: true
    # A vehicle with an attitude hold in its file (the BlueROV2 Heavy) flies its vertical
    # thrusters on the hold law at every step, as ArduSub levels it in its own fast loop; the
    # Girona 500 has none, and this changes nothing for it.
    vertical_autopilot: true
    # The paper adds Gaussian noise to the thruster inputs (Sec. IV-C) without stating sigma
    # (shared/REFERENCE.md). 0.02 = 2 % of full scale: 3 sigma = 0.06, well below the 20 % commands
    # at which a dead thruster must be detected, but large enough that a saturated sway thruster
    # ([-0.5, 0.5]) shows the clipping bias of the paper's Sec. V. Keep it equal to the recovery
    # node's noise sigma, so that its covariance selection models this vehicle.
    command_noise_std: 0.02
    # Sensor noise (ours, not from a source): navigation-filter grade, small against the 0.2 m goal
    # tolerance: 1 cm position, 0.002 rad (0.11 deg) attitude, 5 mm/s DVL-grade velocity,
    # 0.002 rad/s gyro rate.
    position_noise_std: 0.01
    orientation_noise_std: 0.002
    linear_velocity_noise_std: 0.005
    angular_velocity_noise_std: 0.002
    # Thrust feedback noise, N; -1: the vehicle file's thrust_feedback_noise_std, else 1 N
    # (1.1 % of the Girona's 90 N full thrust [COLA2 force limits]; ours), as the fault monitor
    # assumes it.
    thrust_noise_std: -1.0

    # Fault injection (at run time: ros2 param set /mock_vehicle_node fault_thruster 0, then
    # fault_type dead). Thruster order: 0 surge_port, 1 surge_starboard, 2 heave_bow,
    # 3 heave_stern, 4 sway (config/girona500.yaml). -1 / 'none' = healthy.
    # The single-fault shorthand: one fault, beside those of the arrays below.
    fault_thruster: -1
    fault_type: 'none'           # none | dead | partial | stuck | inverted
    fault_value: 0.0             # partial: efficiency in [0, 1] (ADPRL 2014); stuck: command
    fault_start_time: 0.0        # sim s; 0 = as soon as set (also the arrays' default start)
    # Any number of faults, any times (issue #30): parallel arrays, one entry per fault, e.g.
    #   fault_thrusters: ['surge_port', 'sway']     (names, or indices: ['0', '4'])
    #   fault_types: ['dead', 'partial']
    #   fault_values: [0.0, 0.5]                    (or [] : all 0; needed for partial / stuck)
    #   fault_start_times: [10.0, 12.0]             (or [] : all at fault_start_time)
    # An empty fault_types is no array fault. A thruster fails once in the list (the
    # shorthand's included); a set the arrays do not agree on is refused with the reason. At run
    # time set fault_types last (ros2 param set ... fault_types "[dead, partial]"), or all four
    # at once through the set_parameters_atomically service; "[]" empties one.
    fault_thrusters: []
    fault_types: []
    fault_values: []
    fault_start_times: []

    # Model mismatch of the truth against the planning model (1.0 = none) and a constant current
    # (0 = still water): robustness tests only.
    damping_scale: 1.0
    thrust_scale: 1.0
    current_north: 0.0           # m/s
    current_east: 0.0            # m/s
