<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- An ament package built from Cargo (colcon-ros-cargo + cargo-ament-build): launch_scripts/colcon_build.sh. -->
<package format="3">
  <name>nash_agent</name>
  <version>0.1.0</version>
  <description>One player of distributed robust Nash equilibrium seeking as a ROS 2 node (the nash_agent executable): its consensus estimator, extended state observer and control law.</description>
  <maintainer email="nash@example.invalid">nash maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- The messages are compiled into the executable (nash_msgs, the Rust crate); the interface
       package is what ROS 2 tools need to decode them. -->
  <exec_depend>nash_msgs</exec_depend>

  <export>
    <build_type>ament_cargo</build_type>
  </export>
</package>
