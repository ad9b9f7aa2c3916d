<?xml version="1.0"?>
<package format="3">
  <name>pack_msgs_py</name>
  <version>0.1.0</version>
  <description>Interface contract of the packing cell: topic and frame names, QoS profiles, PointCloud2/pose codecs and versioned JSON payloads.</description>
  <maintainer email="dev@packing-cell.local">Packing Cell Team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>pack_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
