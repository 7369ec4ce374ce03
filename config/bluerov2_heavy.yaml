# BlueROV2 Heavy (Blue Robotics) in its vectored layout: 8 T200 thrusters, 4 horizontal vectored
# at 45 degrees and 4 vertical (ArduSub frame "Vectored 6DOF", FRAME_CONFIG 2).
#
# Frames as in girona500.yaml (Fossen's convention): world NED, body FRD (x forward,
# y starboard, z down), origin of the body frame at the centre of buoyancy.
# Thruster order: ArduSub's motor numbers 1..8 (index = motor number - 1), so that a fault on
# "motor 3" of a real vehicle is thruster 2 here.
# A positive command pushes the vehicle along the thruster's `direction`: the direction of
# ArduSub's positive motor output, read off its forward / lateral / throttle factors (below).
#
# Sources:
#   [vB] von Benzon, Sorensen, Uth, Jouffroy, Liniger, Pedersen, "An Open-Source Benchmark
#        Simulator: Control of a BlueROV2 Underwater Robot", J. Mar. Sci. Eng. 2022, 10, 1898
#        (Table A1: mass, volume, inertia, added mass, damping, CoB; the thruster geometry),
#        as transcribed in AndreasKing-Goks/0_THESIS, RESULTS/Util/BlueROV2_param.m (which
#        cites it) and RESULTS/Thruster_Dynamic/Thrust_Allocation.m (the geometry).
#   [Wu] Chu-Jou Wu, "6-DoF Modelling and Control of a Remotely Operated Vehicle", Flinders
#        University 2018, as transcribed in OsloMet-OceanLab/BlueROV2, BlueRov_m_script.m:
#        the same thruster lever arms (yaw arm 0.1888 m, verticals at +-0.120 m, +-0.218 m).
#   [AS] ArduSub, ArduPilot/ardupilot libraries/AP_Motors/AP_Motors6DOF.cpp, case
#        SUB_FRAME_VECTORED_6DOF (roll, pitch, yaw, throttle, forward, lateral factors of
#        motors 1..8), and ardupilot.org/sub/docs/sub-frames.html (the Vectored-6DOF diagram:
#        1 front right, 2 front left, 3 rear right, 4 rear left, 5..8 the verticals in the same
#        order).
#   [BR] Blue Robotics: T200 technical details (thrust at 16 V; the older
#        bluerobotics/bluerobotics.github.io thrusters/t200.md table quotes 5.1 kgf forward,
#        4.1 kgf reverse), the BlueROV2 Heavy Retrofit Kit documentation
#        (bluerobotics.github.io brov2-heavy/index.md: thrusters 5..8 vertical, trim the ballast
#        close to neutral), discuss.bluerobotics.com/t/orientation-of-t200-thruster/12044 (the
#        front horizontal thrusters face backwards, the rear ones forwards).
# Approximations are marked "approx.".

name: bluerov2_heavy
gravity: 9.81                         # m/s^2, standard gravity ([vB] uses 9.81 as well)
mass: 13.5                            # kg [vB]
# [vB]: displaced volume 0.0134 m^3, so rho g V = 131.5 N in fresh water (1000 kg/m^3) and
# 135.0 N in sea water (1027), against a weight of 13.5 * 9.81 = 132.4 N: within 1 % of neutral
# in fresh water. approx.: we take the vehicle trimmed exactly neutral (B = W), as [BR] asks of
# the ballast; the stated tolerance is |B - W| <= 1 % of W.
buoyancy: 132.435                     # N
# [vB]: CoG at the origin, CoB 1 cm above it (r_b = (0, 0, -0.01) m); with our origin at the
# CoB, the CoG is 1 cm below it. A small metacentric height: the vehicle rights itself slowly.
center_of_gravity: [0.0, 0.0, 0.01]   # m, body frame
center_of_buoyancy: [0.0, 0.0, 0.0]   # m, body-frame origin
inertia: [0.26, 0.23, 0.37]           # kg m^2, principal moments about the CoG [vB]
# [vB] (X_udot, Y_vdot, Z_wdot, K_pdot, M_qdot, N_rdot) = (6.3567, 7.1206, 18.6863, 0.1858,
# 0.1348, 0.2215), rounded. approx.: [vB] states added mass and damping about its origin (the
# CoG); we apply them at the CoB, 1 cm away.
added_mass: [6.36, 7.12, 18.69, 0.186, 0.135, 0.222]   # kg, kg m^2 (diagonal)
linear_damping: [13.7, 0.0, 33.0, 0.0, 0.8, 0.0]      # N s/m, N m s/rad [vB]
quadratic_damping: [141.0, 217.0, 190.0, 1.192, 0.470, 1.500]  # N s^2/m^2, N m s^2/rad^2 [vB]
# approx.: none of the sources states a first-order rotor lag for the T200; 0.1 s is our
# estimate of its spin-up (an ESC-driven 76 mm propeller), not a measurement.
thruster_time_constant: 0.1           # s

# Vertical thrusters keep the depth at which planning started with this PD law (command
# units): u = -kp (z - z_ref) - kd w, per vertical thruster, signed by its direction. The gains
# are ours, chosen on this model (doc/vehicles.md): from a 0.5 m offset the hold settles
# without overshoot and ends within 5 cm in 30 s. The thrust law is quadratic (below), so the
# loop is stiff far from z_ref and soft near it: kp is larger than the Girona's to keep it firm
# in the last centimetres, kd damps the approach.
depth_hold:
  kp: 3.0                             # 1/m
  kd: 3.0                             # s/m

# The same vertical thrusters level the vehicle (core/sim/vertical_hold.py): 1 cm between its
# centres of gravity and buoyancy [vB] is too little to keep it level against the horizontal
# thrusters' moments (without this hold the planner's plans rolled 179 deg, issue #29). PD
# gains in units of the vertical group's roll / pitch authority per rad and per rad/s: ours,
# not published, and not tuned yet: of (kp, kd) = (2, 0.5), (4, 1), (2, 1) on two one-dead plans
# (doc/results.md, 21 December 2026) these tilted least (7.5 deg roll, 15.9 deg pitch at most).
# ArduSub's stabilize mode does the same job with its own attitude loop.
attitude_hold:
  kp_roll: 2.0                        # 1/rad
  kd_roll: 0.5                        # s/rad
  kp_pitch: 2.0                       # 1/rad
  kd_pitch: 0.5                       # s/rad

# Thrust is T |s| s for a normalised rotor speed s in [-1, 1], T = max_thrust for s >= 0 and
# reverse_thrust for s < 0. [BR] T200 at 16 V: about 51.5 N (5.25 kgf) forward and 40.2 N
# (4.1 kgf) reverse. approx.: the T200's measured curve is not exactly quadratic (it has a
# dead band of about +-25 us around 1500 us); the quadratic law through the two end points is
# our model of it.
# Positions [vB]: horizontals at (+-0.156, +-0.111, 0.085) m and verticals at
# (+-0.120, +-0.218, 0.0) m from the CoG, [Wu]'s lever arms; shifted here by +0.01 m in z to
# our origin at the CoB. Directions [AS]: a horizontal motor's forward / lateral factors give
# its push (x, y) / sqrt(2) for a positive output; all four push outwards from the corners, the
# front ones backwards and the rear ones forwards (as [BR] says of the real vehicle). Each
# vertical's throttle factor is -1 (a positive output pushes down, +z in FRD); its roll and
# pitch factors agree with the positions (e.g. motor 5, front right: roll +1, pitch -1).
# Command limits: ArduSub's full output range, 1100..1900 us about 1500, as [-1, 1].
thrusters:
  - name: h_front_starboard            # ArduSub motor 1: forward -1, lateral +1, yaw +1
    position: [0.156, 0.111, 0.095]     # m [vB] (+0.01 m to the CoB)
    direction: [-0.7071067811865476, 0.7071067811865476, 0.0]   # [AS]
    command_limits: [-1.0, 1.0]
    max_thrust: 51.5                    # N [BR] forward thrust at 16 V
    reverse_thrust: 40.2                # N [BR] reverse thrust at 16 V
    group: horizontal
  - name: h_front_port                 # ArduSub motor 2: forward -1, lateral -1, yaw -1
    position: [0.156, -0.111, 0.095]    # m [vB]
    direction: [-0.7071067811865476, -0.7071067811865476, 0.0]  # [AS]
    command_limits: [-1.0, 1.0]
    max_thrust: 51.5                    # N [BR]
    reverse_thrust: 40.2                # N [BR]
    group: horizontal
  - name: h_rear_starboard             # ArduSub motor 3: forward +1, lateral +1, yaw -1
    position: [-0.156, 0.111, 0.095]    # m [vB]
    direction: [0.7071067811865476, 0.7071067811865476, 0.0]    # [AS]
    command_limits: [-1.0, 1.0]
    max_thrust: 51.5                    # N [BR]
    reverse_thrust: 40.2                # N [BR]
    group: horizontal
  - name: h_rear_port                  # ArduSub motor 4: forward +1, lateral -1, yaw +1
    position: [-0.156, -0.111, 0.095]   # m [vB]
    direction: [0.7071067811865476, -0.7071067811865476, 0.0]   # [AS]
    command_limits: [-1.0, 1.0]
    max_thrust: 51.5                    # N [BR]
    reverse_thrust: 40.2                # N [BR]
    group: horizontal
  - name: v_front_starboard            # ArduSub motor 5: throttle -1, roll +1, pitch -1
    position: [0.120, 0.218, 0.01]      # m [vB] (+0.01 m to the CoB)
    direction: [0.0, 0.0, 1.0]          # [AS]
    command_limits: [-1.0, 1.0]
    max_thrust: 51.5                    # N [BR]
    reverse_thrust: 40.2                # N [BR]
    group: vertical
  - name: v_front_port                 # ArduSub motor 6: throttle -1, roll -1, pitch -1
    position: [0.120, -0.218, 0.01]     # m [vB]
    direction: [0.0, 0.0, 1.0]          # [AS]
    command_limits: [-1.0, 1.0]
    max_thrust: 51.5                    # N [BR]
    reverse_thrust: 40.2                # N [BR]
    group: vertical
  - name: v_rear_starboard             # ArduSub motor 7: throttle -1, roll +1, pitch +1
    position: [-0.120, 0.218, 0.01]     # m [vB]
    direction: [0.0, 0.0, 1.0]          # [AS]
    command_limits: [-1.0, 1.0]
    max_thrust: 51.5                    # N [BR]
    reverse_thrust: 40.2                # N [BR]
    group: vertical
  - name: v_rear_port                  # ArduSub motor 8: throttle -1, roll -1, pitch +1
    position: [-0.120, -0.218, 0.01]    # m [vB]
    direction: [0.0, 0.0, 1.0]          # [AS]
    command_limits: [-1.0, 1.0]
    max_thrust: 51.5                    # N [BR]
    reverse_thrust: 40.2                # N [BR]
    group: vertical
