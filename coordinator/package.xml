<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- An ament package built from Cargo (colcon-ros-cargo + cargo-ament-build): launch_scripts/colcon_build.sh. -->
<package format="3">
  <name>nash_coordinator</name>
  <version>0.1.0</version>
  <description>The plant and the lockstep driver of a distributed robust Nash equilibrium seeking run as a ROS 2 node (nash_coordinator), with nash_report, nash_sweep and nash_generate.</description>
  <maintainer email="nash@example.invalid">nash maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- The messages are compiled into the executable (nash_msgs, the Rust crate); the interface
       package is what ROS 2 tools need to decode them. -->
  <exec_depend>nash_msgs</exec_depend>

  <export>
    <build_type>ament_cargo</build_type>
  </export>
</package>
