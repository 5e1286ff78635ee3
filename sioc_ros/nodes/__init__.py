"""The rclpy layer: nodes and ROS I/O (the only package of sioc that imports rclpy)."""
