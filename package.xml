<?xml version="1.0"?>
<package format="3">
  <name>auv_nacfb</name>
  <version>0.1.0</version>
  <description>
    3D path following of an underactuated AUV with neuro-adaptive command filtered
    backstepping (NACFB): plant simulator, path guidance, NACFB and comparison
    controllers, disturbance generator and bag tools, over ROS 2 topics.
  </description>
  <maintainer email="auv_nacfb@example.com">auv_nacfb developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key is a ROS package of Kilted (kilted/distribution.yaml) or a rosdep key of
       ros/rosdistro rosdep/python.yaml; docs/install.md has the table with the lines.
       test/test_package_xml.py checks that every module the package and its tests import
       is declared here. -->
  <!-- setup.py builds with setuptools (colcon, pip) -->
  <buildtool_depend>python3-setuptools</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <!-- the topic contract's message packages (msg_defs/contract.yaml) -->
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- /tf, /tf_static: published when tf2_msgs is installed (no PyPI wheel: the venv skips
       them, the bags carry them anyway) -->
  <exec_depend>tf2_msgs</exec_depend>
  <!-- the launch files' loopback-only profile and the launcher's shared-memory cleanup are
       Fast DDS's -->
  <exec_depend>rmw_fastrtps_cpp</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- the sweep's progress bar (auv_nacfb/sweep_report.py) -->
  <exec_depend>python3-tqdm</exec_depend>
  <!-- pip keys (rosdep installs them with pip): rosbags; mcap-ros2-support, which brings
       mcap (no key of its own) -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- foxglove_bridge needs foxglove-sdk: PyPI, no rosdep key (docs/install.md);
       requirements.txt -->
  <!-- auv-nacfb sweep needs dask, distributed (the cluster) and pyarrow (results.parquet):
       PyPI, no rosdep keys in ros/rosdistro (docs/install.md); requirements.txt -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-catkin-pkg</test_depend>
  <!-- the WebSocket client of test/test_foxglove_bridge.py -->
  <test_depend>python3-websockets</test_depend>
  <!-- pytest-rerunfailures (the DDS tests' single re-run, test/conftest.py) has no rosdep
       key: pip install -r requirements.txt (docs/install.md) -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
