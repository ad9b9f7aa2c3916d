<?xml version="1.0"?>
<package format="3">
  <name>pack_affordance</name>
  <version>0.1.0</version>
  <description>Learned object-object affordance for placement: model, training, inference and the affordance node.</description>
  <maintainer email="dev@packing-cell.local">Packing Cell Team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>pack_msgs_py</exec_depend>
  <exec_depend>pack_sim</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
