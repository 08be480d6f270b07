<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pulsatile_pump_interfaces</name>
  <version>0.1.0</version>
  <description>
    Messages and services of the pulsatile flow rig (pulsatile_pump): flow sample blocks with a
    header stamped from the rig's sample clock, period starts, numbered duty tables, per-period
    metrics as named fields, the controller's state, and the re-identification service.
  </description>
  <maintainer email="maintainers@pulsatile-pump.invalid">pulsatile_pump maintainers</maintainer>
  <license>MIT</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>std_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
