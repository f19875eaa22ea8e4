"""ROS 2 nodes of quadrnn_ros: thin glue between messages and the ROS-free core."""
