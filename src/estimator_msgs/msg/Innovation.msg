# Measurement update of one scalar sensor channel, in the channel's SI unit
# (m/s^2 for accelerometers, rad/s for gyros, m/s for wheel speeds).

string sensor       # channel name as in the estimator configuration, e.g. "accel_front_y"
float64 measured    # measured value z
float64 predicted   # value predicted by the model before the update, h(x)
float64 innovation  # measured - predicted
float64 std         # innovation standard deviation, sqrt of the diagonal element of S = H P H' + R
bool accepted       # false when the sample was rejected (gated out, NaN/inf, out of physical range)
float64 nis         # normalised innovation squared of this channel, (innovation / std)^2
float64 gate        # NIS threshold this channel was tested against (chi-square); +inf when not gated
