# Girona 500 AUV in its 5-thruster layout (2 surge, 2 heave, 1 sway), as used by Jamali et al.,
# "Covariance analysis as a measure of policy robustness", OCEANS 2014.
#
# Frames (Fossen's convention): world NED (x north, y east, z down), body FRD (x forward,
# y starboard, z down), origin of the body frame at the centre of buoyancy.
# Thruster order (COLA2's): 0 surge_port, 1 surge_starboard, 2 heave_bow, 3 heave_stern, 4 sway.
# A positive command pushes the vehicle along the thruster's `direction`.
#
# Sources: [UWSim] uji-ros-pkg/underwater_simulation,
#   underwater_vehicle_dynamics/config/dynamics_g500.yaml; [Stonefish] Tests/Data/
#   girona500auv_full.scn; [COLA2] the Girona 500 thruster allocator; see shared/REFERENCE.md.
# Where they disagree, the choice and its reason are written beside the number.

name: girona500
gravity: 9.81                         # m/s^2, standard gravity
mass: 98.0                            # kg [UWSim]
# Neutrally buoyant [UWSim]: buoyancy sphere r = 0.286 m, rho = 1000 kg/m^3 gives
# 4/3 pi r^3 rho g = 961.3 N, equal to the weight 98 kg * 9.81 = 961.38 N; we take the weight.
buoyancy: 961.38                      # N
center_of_gravity: [0.0, 0.0, 0.05]   # m, body frame, below the centre of buoyancy [UWSim]
center_of_buoyancy: [0.0, 0.0, 0.0]   # m, body-frame origin [UWSim]
inertia: [8.0, 8.0, 8.0]              # kg m^2, principal moments about the CoG [UWSim]
added_mass: [49.0, 49.0, 49.0, 0.0, 0.0, 0.0]        # kg, kg m^2 (diagonal) [UWSim]
linear_damping: [0.0, 0.0, 0.0, 130.0, 130.0, 130.0]  # N s/m, N m s/rad [UWSim]
# [UWSim] quotes (148, 148, 148, 180, 180, 180). With 2 x 90 N of surge thrust (below) that
# gives a top surge speed of sqrt(180 / 148) = 1.10 m/s, against the 0.7 m/s quoted for
# Girona 500 (the UWSim numbers are labelled "ODIN" elsewhere). We keep UWSim's rotational
# terms and scale its translational ones, isotropically, so that the top surge speed is
# 0.7 m/s: 180 N / (0.7 m/s)^2 = 367 N s^2/m^2 (a factor 2.48).
quadratic_damping: [367.0, 367.0, 367.0, 180.0, 180.0, 180.0]  # N s^2/m^2, N m s^2/rad^2
# First-order lag of the rotor speed, tau = 0.2 s [UWSim].
thruster_time_constant: 0.2           # s

# Vertical thrusters keep the depth at which planning started with this PD law (command
# units): u = -kp (z - z_ref) - kd w. The horizontal-plane recovery of the paper leaves heave
# to the original controller; the gains are ours, tuned by hand on this model.
depth_hold:
  kp: 1.0                             # 1/m
  kd: 2.0                             # s/m

# Thrust is max_thrust * |s| s for a normalised rotor speed s in [-1, 1]: the quadratic law
# c_t |n| n of [UWSim] (c_t = 6.835e-5, n = 1500 rpm * command, 154 N at full command),
# rescaled to [COLA2]'s force limits of about +90 / -100 N: we take the smaller, 90 N, for both
# directions ([Stonefish] quotes about 140 N static thrust; 154 N would give 1.4 m/s). A
# thruster may state `reverse_thrust` (N at s = -1; default: its max_thrust, as here): the
# 10 % more of [COLA2]'s reverse limit is left out, so that this file's results stay those of
# the paper's symmetric model.
# Positions are [Stonefish]'s (the real vehicle's geometry) rather than UWSim's idealised
# lever arms (dh = 0.4 m, dv = 0.35 m). Command limits as in the paper (Sec. V): surge and heave
# [-1, 1], sway [-0.5, 0.5].
thrusters:
  - name: surge_port
    position: [-0.330, -0.259, -0.021]   # m [Stonefish SurgePort]
    direction: [1.0, 0.0, 0.0]
    command_limits: [-1.0, 1.0]
    max_thrust: 90.0                     # N [COLA2]
    group: horizontal
  - name: surge_starboard
    position: [-0.330, 0.259, -0.021]    # m [Stonefish SurgeStarboard]
    direction: [1.0, 0.0, 0.0]
    command_limits: [-1.0, 1.0]
    max_thrust: 90.0                     # N [COLA2]
    group: horizontal
  - name: heave_bow
    position: [0.535, 0.0, -0.314]       # m [Stonefish HeaveBow]
    direction: [0.0, 0.0, 1.0]
    command_limits: [-1.0, 1.0]
    max_thrust: 90.0                     # N [COLA2]
    group: vertical
  - name: heave_stern
    position: [-0.583, 0.0, -0.314]      # m [Stonefish HeaveStern]
    direction: [0.0, 0.0, 1.0]
    command_limits: [-1.0, 1.0]
    max_thrust: 90.0                     # N [COLA2]
    group: vertical
  - name: sway
    position: [-0.063, 0.031, -0.021]    # m [Stonefish Sway]
    direction: [0.0, 1.0, 0.0]
    command_limits: [-0.5, 0.5]          # the paper, Sec. V
    max_thrust: 90.0                     # N [COLA2]
    group: horizontal
