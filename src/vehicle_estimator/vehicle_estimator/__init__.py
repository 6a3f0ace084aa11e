"""Combined state and parameter estimation of vehicle handling dynamics (ROS-free core)."""
