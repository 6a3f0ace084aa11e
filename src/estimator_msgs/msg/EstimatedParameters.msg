# The parameters adapted by the estimator (/estimator/parameters).
# Plotting tip: PlotJuggler's "use field [name] as array index" option turns
# parameters[i].value into parameters/<name>/value.

# stamp: the measurement time of the last update; frame_id: the vehicle body frame.
std_msgs/Header header

EstimatedParameter[] parameters  # every configured parameter, in configuration order

bool adapting  # true while parameter adaptation is enabled (see the SetAdaptation service)
