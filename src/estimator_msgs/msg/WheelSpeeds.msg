# Wheel speeds of the four wheels (input of the estimator).
# Each value is the wheel's angular speed times its rolling radius [m/s]:
# equal to the forward speed u when the tyre is free rolling; positive when rolling forward.
# NaN where a wheel is not measured.

# stamp: time the speeds were measured; frame_id: the vehicle body frame, e.g. "base_link".
std_msgs/Header header

float64 front_left   # [m/s]
float64 front_right  # [m/s]
float64 rear_left    # [m/s]
float64 rear_right   # [m/s]
