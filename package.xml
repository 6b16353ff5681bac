<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lander_guidance</name>
  <version>0.1.0</version>
  <description>Real-time optimal landing guidance by deep neural networks: indirect optimal control, datasets, learning, evaluation, and the simulator, guidance and recorder nodes.</description>
  <maintainer email="lander-guidance@example.org">lander_guidance developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>  <!-- launch/landing.launch.py (ros2 launch) -->
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-h5py</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>  <!-- dispersion sets (lander_sim/dispersions.py) -->
  <!-- from PyPI (no rosdep keys): mcap, mcap-ros2-support, numba, casadi, torch (training only), cvxpy and clarabel (the convex guidance); see requirements.txt -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
