<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>quadrnn_ros</name>
  <version>0.1.0</version>
  <description>
    Adaptive backstepping trajectory-tracking controller with an RNN uncertainty observer for
    a DJI Matrice 100 quadrotor, with a software-in-the-loop simulator and trajectory generator.
  </description>
  <maintainer email="dev@quadrnn.invalid">quadrnn dev</maintainer>
  <license>Apache-2.0</license>

  <!-- headers for the RNN observer's optional compiled kernel (setup.py ext_modules) -->
  <build_depend>python3-dev</build_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- for launch/sil.launch.py and launch/controller.launch.py (ros2bag: record:=true) -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2bag</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- process statistics in the benchmarks and the campaign -->
  <exec_depend>python3-psutil</exec_depend>
  <!-- rosbags (the SIL runner's MCAP recording, and `identify` reading flight logs) has no
       rosdep key: it is pip-installed (requirements.txt); the SIL runner works without it
       unless a recording is asked for, and `identify` says so in one line when it is missing -->
  <!-- The bridge node needs roslibpy 2.x (rosbridge client): rosdep has no key for it (no
       python3-roslibpy, no pip key in rosdistro's python.yaml) and Ubuntu/Debian ship no
       package, so it is pip-installed (requirements.txt pins it and its Twisted/Autobahn). -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
