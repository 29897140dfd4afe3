<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- An ament package built from Cargo (colcon-ros-cargo + cargo-ament-build): launch_scripts/colcon_build.sh. -->
<package format="3">
  <name>nash_bench</name>
  <version>0.1.0</version>
  <description>nash_bench: how fast distributed robust Nash equilibrium seeking runs go, in process, distributed, at scale and in real time under faults.</description>
  <maintainer email="nash@example.invalid">nash maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- It starts nash_coordinator and nash_agent; the interface package is what ROS 2 tools need
       to decode the messages. -->
  <exec_depend>nash_msgs</exec_depend>

  <export>
    <build_type>ament_cargo</build_type>
  </export>
</package>
