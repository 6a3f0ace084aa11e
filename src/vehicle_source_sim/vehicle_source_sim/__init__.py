"""Reference vehicle simulator (ROS-free library)."""
