"""ROS 2 nodes and tools of the suite (rclpy): EKF node, bag recorder and player, demo launcher.

The nodes hold no algorithm: the estimator is ``vehicle_estimator.estimator.Estimator``, the
topic contract and the message contents are ``vehicle_estimator.interface`` (plain dicts), and
what the node reads and its timing rules are ``vehicle_estimator.nodes.inputs`` and
``vehicle_estimator.bags.stream.LiveTimeline`` (ROS-free, the replay's rules).

Importing this package does not import rclpy; each node module does.
"""
