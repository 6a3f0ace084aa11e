# All sensor channels of one measurement update (/estimator/innovations).
# Plotting tip: PlotJuggler's "use field [name] as array index" option (field "sensor")
# turns sensors[i].innovation into sensors/<sensor>/innovation.

# stamp: the measurement time of the update; frame_id: the vehicle body frame.
std_msgs/Header header

Innovation[] sensors  # one entry per scalar channel of this update

float64 nis  # joint NIS of the accepted channels, innovation' S^-1 innovation (full S, not the sum)
int32 dof    # degrees of freedom of nis: the number of accepted channels
