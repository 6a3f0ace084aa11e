<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vehicle_source_sim</name>
  <version>0.1.0</version>
  <description>Reference ("source") vehicle simulator: full-body vehicle model with suspension, combined-slip Pacejka tyres and wheel spin, producing ground truth and physical sensor signals.</description>
  <maintainer email="maintainers@users.noreply.example">vehicle-estimator maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every top-level import of vehicle_source_sim/ has a key here (checked by
       test/ros/test_package_manifest.py); scipy, rcl_interfaces and std_srvs are used only
       through vehicle_estimator, which declares them. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>estimator_msgs</exec_depend>
  <exec_depend>vehicle_estimator</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- rosdep defines python3-numba for Debian (Ubuntu: bionic and focal only) -->
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
