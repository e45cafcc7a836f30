<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
    <name>audio_common_msgs</name>
    <version>4.0.10</version>
    <description>audio_common_msgs</description>
    <maintainer email="mgons@unileon.es">Miguel Ángel González Santamarta</maintainer>
    <license>MIT</license>
    <buildtool_depend>ament_cmake</buildtool_depend>
    <member_of_group>rosidl_interface_packages</member_of_group>
    <depend>std_msgs</depend>
    <export>
        <build_type>ament_cmake</build_type>
        <build_depend>rosidl_default_generators</build_depend>
        <exec_depend>rosidl_default_runtime</exec_depend>
    </export>
</package>