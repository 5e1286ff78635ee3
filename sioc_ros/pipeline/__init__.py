"""ROS-free message handling shared by the nodes and offline (bag) estimation."""
