# One physical parameter adapted by the estimator, in SI units.

string name    # parameter name as in the estimator configuration, e.g. "a" (CoG to front axle)
float64 value  # current estimate [SI unit of the parameter: m, kg, kg*m^2, N/rad, ...]
float64 std    # one standard deviation of the estimate [same unit]; NaN when unknown
float64 lower  # lower bound the estimate is kept within [same unit]; -inf when unbounded
float64 upper  # upper bound the estimate is kept within [same unit]; +inf when unbounded
