<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>auv_fault_recovery</name>
  <version>0.1.0</version>
  <description>
    Thruster-fault recovery for an AUV (Girona 500): fault monitoring and online policy search
    for the remaining thrusters, after Jamali et al., OCEANS 2014.
  </description>
  <maintainer email="maintainer@example.com">auv_fault_recovery maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- The nodes are managed (lifecycle) nodes: rclpy.lifecycle's services and events. -->
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- numba brings llvmlite, which core/sim/_open_loop_kernel.py also imports to set an LLVM option -->
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- Every key above resolves with rosdistro's rosdep files. Optional, so not listed (they
       have no rosdep key, neither a Debian package nor a python.yaml pip key):
       casadi (pip install casadi: CasADi with IPOPT) for the NMPC peer, core/control/mpc.py;
       the recovery node refuses strategy mpc and portfolio_mpc without it, with that reason,
       and runs every other strategy;
       dask and distributed (pip install dask distributed) for recovery_campaign,
       auv_fault_recovery/campaign, which imports them only when it runs.
       The pip/venv path (make) installs all three from requirements.txt. -->
  <!-- Only for ros2 launch; the pip/venv path has no launch wheels. -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>ament_copyright</test_depend>
  <test_depend>domain_coordinator</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
