<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pmech_ros</name>
  <version>0.1.0</version>
  <description>Simulation and computed-torque control of a planar five-bar (RR-RR) laser-beam
    steering mechanism, with auxiliary elbow drives that carry it through type-II singularities.</description>
  <maintainer email="dev@pmech.invalid">pmech developers</maintainer>
  <license>Apache-2.0</license>

  <!-- every module the code imports at run time (tests/test_package_xml.py checks it) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <!-- the managed nodes (rclpy.lifecycle) and pmech run's lifecycle manager -->
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <!-- launch/cell.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- pip keys of resource/rosdep.yaml: noble's python3-matplotlib (3.6) and python3-ezdxf
       (< 1.3) are older than requirements.txt needs -->
  <exec_depend>python3-matplotlib-pmech-pip</exec_depend>
  <!-- pmech calibrate: Levenberg-Marquardt (scipy.optimize.least_squares) -->
  <exec_depend>python3-scipy</exec_depend>
  <!-- pmech job: DXF part drawings -->
  <exec_depend>python3-ezdxf-pmech-pip</exec_depend>
  <!-- pmech sweep on a Dask cluster: a pip key of resource/rosdep.yaml (noble's is older) -->
  <exec_depend>python3-dask-distributed-pmech-pip</exec_depend>
  <!-- pmech run with the canopen driver: CiA 402 drives over CANopen (a pip key of
       resource/rosdep.yaml: noble has no canopen 2.4; it brings python-can) -->
  <exec_depend>python3-canopen-pmech-pip</exec_depend>
  <!-- pip key of rosdistro: mcap-ros2-support depends on the `mcap` library (with zstandard
       and lz4) that the bag writer, reader, player and recorder import -->
  <exec_depend>mcap-ros2-support</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- pip key of rosdistro: the independent bag reader the tests read our bags with -->
  <test_depend>python3-rosbags-pip</test_depend>
  <!-- lint tools without a rosdep key, pip only (requirements.txt): ruff, import-linter, mypy -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
