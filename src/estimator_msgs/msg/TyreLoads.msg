# Vertical tyre loads Fz of the four wheels [N], positive in compression (ground pushing up, +z).
# NaN where unknown.

# stamp: the measurement time the loads refer to; frame_id: the vehicle body frame.
std_msgs/Header header

float64 front_left   # [N]
float64 front_right  # [N]
float64 rear_left    # [N]
float64 rear_right   # [N]

# one standard deviation of each load [N]; 0 for ground truth; NaN when not estimated
float64 front_left_std
float64 front_right_std
float64 rear_left_std
float64 rear_right_std
