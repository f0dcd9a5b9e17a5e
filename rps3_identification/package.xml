<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rps3_identification</name>
  <version>0.1.0</version>
  <description>One-shot identification (Tao et al. 2017, Sec. 3.2) as a non-blocking ROS 2 service</description>
  <maintainer email="rps3@example.invalid">rps3</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rps3_msgs_py</exec_depend>
  <exec_depend>rps3_graph</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
