# Vehicle handling state: estimated (/estimator/state) or true (/vehicle/ground_truth).
# SI units, REP-103 body axes (x forward, y left, z up); u, v are the velocity of the reference
# point O on the roll axis below the centre of gravity (the CoG's lateral velocity is v - h p).
# Every quantity is a named scalar field, so plotting tools (PlotJuggler, Foxglove) can plot
# it directly; the full covariance is carried as well for tools that need it.
# NaN marks a value that is unknown or not provided by the publisher (note that the ROS
# default of a float64 field is 0, so publishers set NaN explicitly).

# stamp: the measurement time the state refers to (never wall time);
# frame_id: the vehicle body frame, e.g. "base_link".
std_msgs/Header header

# --- state ---
float64 u         # longitudinal velocity, along +x [m/s]
float64 v         # lateral velocity, along +y (to the left) [m/s]
float64 p         # roll rate, about +x [rad/s]
float64 r         # yaw rate, about +z (positive turning left) [rad/s]
float64 roll      # roll angle, about +x (positive right side down) [rad]
float64 sideslip  # sideslip angle of the point of u, v: atan2(v, u) [rad] (the estimator: at its sideslip_point)

# --- one standard deviation of each state [same unit as the state] ---
# From the filter covariance; 0 in ground-truth messages; NaN when not estimated.
float64 u_std
float64 v_std
float64 p_std
float64 r_std
float64 roll_std
float64 sideslip_std

# --- full covariance ---
# Covariance of the filter's state vector (which may be augmented with adapted parameters),
# row-major, len(state_names)^2 elements; the order of rows and columns is state_names.
# Empty in ground-truth messages.
float64[] covariance
string[] state_names  # names of the state-vector elements, e.g. ["u", "v", "p", "r", "roll", "a"]

# --- truth-only extras (ground truth from the simulator; NaN from the estimator) ---
float64 pitch           # pitch angle, about +y (positive nose down) [rad]
float64 heave           # vertical displacement of the CoG from its static position, along +z [m]
float64 fz_front_left   # vertical tyre load [N]
float64 fz_front_right  # [N]
float64 fz_rear_left    # [N]
float64 fz_rear_right   # [N]
