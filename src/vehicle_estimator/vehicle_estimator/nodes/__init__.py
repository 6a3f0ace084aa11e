"""ROS 2 nodes and tools of the suite (rclpy): EKF node, bag recorder and player, demo launcher.

The nodes hold no algorithm: the estimator is ``vehicle_estimator.estimator.Estimator``, the
topic contract and the message contents are ``vehicle_estimator.interface`` (plain dicts), and
the sample synchronisation rules are ``vehicle_estimator.nodes.sync`` (ROS-free).

Importing this package does not import rclpy; each node module does.
"""
