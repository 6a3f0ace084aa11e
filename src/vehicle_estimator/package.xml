<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vehicle_estimator</name>
  <version>0.1.0</version>
  <description>Combined state and parameter estimation of vehicle handling dynamics: adaptive extended Kalman filter on a 3-DOF + speed model with combined-slip Pacejka tyres.</description>
  <maintainer email="maintainers@users.noreply.example">vehicle-estimator maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every top-level import of vehicle_estimator/, launch/ and test/ has a key here or is named
       in the comments below (checked by test/ros/test_package_manifest.py). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosidl_parser</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>estimator_msgs</exec_depend>
  <!-- launch/*.launch.py, run with `ros2 launch vehicle_estimator ...` -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- numba brings llvmlite. rosdep defines python3-numba for Debian, for Ubuntu only bionic and
       focal: on Ubuntu noble skip the key (rosdep's skip-keys option) and pip install numba. -->
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tornado</exec_depend>
  <exec_depend>python3-bokeh-pip</exec_depend>
  <!-- Imported without a rosdep key (pip install rosbags rich lz4 foxglove-sdk
       commonroad-vehicle-models dask[distributed] pyarrow):
       rosbags: bag files (reading, writing, type stores);
       backports: backports.zstd, zstd-compressed MCAP chunks, installed with rosbags
         (compression: compression.zstd, the same in the standard library of Python 3.14);
       lz4: lz4-compressed MCAP chunks only;
       rich: the terminal monitor only;
       foxglove: foxglove-sdk, the opt-in Foxglove live server only;
       vehiclemodels: commonroad-vehicle-models, the accuracy suite's CommonRoad source only;
       dask: dask[distributed], the fleet tools only (vehicle-estimator fleet);
       pyarrow: Parquet output, the fleet tools and replay format parquet only.
       Not declared: vehicle_source_sim (demo, experiments, `vehicle-estimator bags simulate`),
       which depends on this package; build it from this workspace. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-packaging</test_depend>
  <!-- Tests also import, without a rosdep key: mcap (pip install mcap mcap-ros2-support). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
