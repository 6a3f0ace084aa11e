# Front road-wheel steering angle (input of the estimator).
# SI units, REP-103 body axes (x forward, y left, z up).

# stamp: time the angle was measured (sensor time, never the publish time);
# frame_id: the vehicle body frame, e.g. "base_link".
std_msgs/Header header

# Front road-wheel angle (not the hand-wheel angle) [rad]; positive steers to the left
# (a positive rotation about +z). Mean of the two front wheels when they differ.
float64 angle
