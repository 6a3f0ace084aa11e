"""ROS 2 node of the source simulator (``sim_node``). Importing this package does not import rclpy."""
