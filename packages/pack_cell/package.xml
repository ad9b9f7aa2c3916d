<?xml version="1.0"?>
<package format="3">
  <name>pack_cell</name>
  <version>0.1.0</version>
  <description>The packing cell: placement loop (thesis algorithm 1), packer node, order reports, evaluation suite, venv bring-up, launch file and the cell config.</description>
  <maintainer email="dev@packing-cell.local">Packing Cell Team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>pack_msgs_py</exec_depend>
  <exec_depend>pack_sim</exec_depend>
  <exec_depend>pack_perception</exec_depend>
  <exec_depend>pack_affordance</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
