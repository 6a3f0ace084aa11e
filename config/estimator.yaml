# Estimator configuration (validated at start-up by vehicle_estimator.config).
# Axes: ROS REP-103 body axes (x forward, y left, z up); SI units throughout.

# Observer-model parameters (Table 1 of the paper). Omitted ones take their Table 1 defaults;
# valid names: Ixx Izz Ixz m b c h h0 hf hr tf tr Kf Kr Bf Br B C D E C_alpha K_x mu C_alpha_f C_alpha_r
# C_alpha_load roll_steer_f roll_steer_r camber_f camber_r camber_gain_f camber_gain_r camber_thrust
# C_alpha_load_shape mu_load K_x_load CdA rho_air ClA aero_balance f_rr brake_share_rear
# bias_accel_x bias_accel_y bias_gyro_x bias_gyro_z (C_alpha gives both axles;
# C_alpha_f / C_alpha_r the front / rear tyres where they differ; C_alpha_load in [0, 1] how
# the cornering stiffness grows with the tyre's load: 0 not at all, the paper's tyre, 1 in
# proportion or, with C_alpha_load_shape
# 1 / p_Ky2, by Pacejka's law; mu_load the friction's load sensitivity p_Dy2 / p_Dy1; K_x_load
# the slip stiffness's, in [0, 1] as C_alpha_load's (1: K_x proportional to the load);
# roll_steer_* the road-wheel steer per roll, rad/rad, positive left per right side down;
# camber_* the static camber, rad, ISO (top outboard positive); camber_gain_* the wheels' lean
# relative to the road per roll (1: with the body); camber_thrust C_gamma / C_alpha of the tyre;
# CdA (m^2), rho_air and f_rr (the free-rolling tyres' rolling resistance) the road load;
# ClA (m^2) the downforce rho_air ClA u^2 / 2, aero_balance its front axle's share (0.5);
# brake_share_rear the rear brakes' torque over the front's; bias_* the offset of every sensor
# of that kind (m/s^2, rad/s; adapt them to estimate them); all 0 by default (rho_air 1.2),
# the paper's model; see docs/observer_model.md).
vehicle:
  m: 830.0          # kg
  Ixx: 600.0        # kg m^2, roll inertia about the CoG (see model.roll_inertia)
  Izz: 1300.0       # kg m^2
  Ixz: 80.0         # kg m^2
  b: 1.1            # m, CoG to front axle
  c: 1.4            # m, CoG to rear axle
  h: 0.347          # m, CoG above the roll axis
  h0: 0.3           # m, roll axis above ground below the CoG
  hf: 0.45          # m, roll axis below CoG level at the front axle
  hr: 0.25          # m, roll axis below CoG level at the rear axle
  tf: 1.5           # m
  tr: 1.5           # m
  Kf: 34000.0       # N m/rad
  Kr: 22500.0       # N m/rad
  Bf: 1700.0        # N m s/rad
  Br: 1700.0        # N m s/rad
  C_alpha: 35000.0  # N/rad per tyre, both axles (or C_alpha_f and C_alpha_r)
  K_x: 35000.0      # N per unit slip, per tyre
  mu: 1.0

# Modelling options (not vehicle parameters).
model:
  roll_inertia: cog     # cog: Ixx about the CoG, Ixx + m h^2 about the roll axis; roll_axis: as printed
  u_min: 0.5            # m/s, slip regularisation at low speed
  fz_iterations: 2      # fixed-point passes of the load transfer (9)
  slip_point: roll_axis # whose lateral velocity the tyres take in (8): roll_axis (as printed), roll_centres, cog
  driven_axle: front    # front or rear: whose wheels' speed is w (the mapping's front_* or rear_* wheels)
  pitch_load_transfer: false  # true: loads move front <-> rear with the longitudinal acceleration (braking,
                              # accelerating); not in the paper's (9)
  differential: locked  # locked: both wheels of an axle at its slip, each with its own load's force
                        # (the paper's); open: the same force on both (an open differential, brakes
                        # that take both wheels alike; docs/observer_model.md)

# Sensors: standard names (ax_front, ay_front, ax_rear, ay_rear, roll_rate, yaw_rate, speed)
# take their standard positions; any entry may set kind (accel_x, accel_y, gyro_x, gyro_z,
# speed), axle (front, rear, cog: the reference its x is measured from), x, y, z (m; z above
# the roll axis).
sensors:
  ax_front: {kind: accel_x, axle: front, x: 0.0, y: 0.0, z: 0.3}
  ay_front: {kind: accel_y, axle: front, x: 0.0, y: 0.0, z: 0.3}
  ax_rear:  {kind: accel_x, axle: rear,  x: 0.0, y: 0.0, z: 0.5}
  ay_rear:  {kind: accel_y, axle: rear,  x: 0.0, y: 0.0, z: 0.5}
accelerometer_model: specific_force   # or: paper (eq. (10) without gravity)

# Parameters appended to the state (Sec. 3.3), by name: initial value, initial std, bounds, and
# optionally drift: how far the parameter may drift per minute (1 sigma, relative to its vehicle
# value above, or to its std for one at 0; e.g. 0.05 for 5 %/min), which replaces the noise
# file's random walk for it. Larger drift: faster adaptation, noisier estimate; the noise files
# of config/noise/ carry the drift of their name (lambda), identified on a run whose parameters
# drift so. A sensor's offset (bias_gyro_z, bias_accel_y, ...: vehicle value 0) is estimated as
# a constant without a drift, e.g. bias_gyro_z: {std: 0.05}; it needs varied driving
# (docs/observer_model.md, "(10) sensors").
adapt:
  h: {initial: 0.7, std: 0.3, lower: 0.0, upper: 1.5}
  b: {initial: 0.2, std: 0.5, lower: 0.05, upper: 2.4}

# Noise matrices Q, R, S (file written by `vehicle-estimator identify`); path relative to this file.
# adaptive: false, true (the defaults below) or a mapping of them: R (per sensor) and the vehicle
# states' part of Q estimated on-line from the innovations (covariance matching, Sage-Husa with
# forgetting; docs/observer_model.md, "Adaptive noise"), started from the file's matrices. memory
# (s): forgetting time constant; prior (s): the weight of the file's R at the start (the file's Q
# keeps the weight of a full memory); floor, ceiling: each variance within these times the file's;
# interval (s): how often the filter's matrices are updated. Frozen while the filter is reset,
# diverged or physically impossible.
noise:
  file: noise/ekf_h_b_lambda0.2.yaml
  adaptive: false   # or e.g. {R: true, Q: true, memory: 20.0, prior: 2.0, floor: 1.0e-4, ceiling: 100.0, interval: 1.0}

filter:
  T: 0.02                   # s, sample time
  discretisation: rk4       # propagation over a sample: rk4, or euler (eq. (21) as printed)
  inputs: interval          # steer and wheel speed over the sample: interval (linear between the
                            # samples: no T/2 lag) or held (from the start of the sample, as printed);
                            # the noise file must be identified with the same two settings
  correlation: full         # full, paper or none (see docs/observer_model.md)
  jacobian: forward         # forward (one pass on the recorded model), complex_step, or central_difference (the paper's)
  native: auto              # forward mode as C compiled on this machine (auto, where a C compiler is at
                            # hand; about half the step time) or off (the tape's interpreter, no compiler)
  gate_probability: null    # per-sensor innovation gate, e.g. 0.9999; null: no gating

initial_state_std: {u: 0.5, v: 0.2, p: 0.1, r: 0.05, roll: 0.02}
input_timeout: 0.5          # s, steer / wheel speed older than this holds the estimate
# Where the estimate's sideslip is taken: reference (the point O on the roll axis below the CoG,
# atan2(v, u): ISO 8855's vehicle sideslip, what most simulators give), cog (the CoG, whose
# lateral velocity has the roll term v - h p) or a point of the body placed as a sensor is, e.g.
# an optical sensor's: {axle: front, x: 0.9, y: -0.5, z: 0.1} (m: x ahead of that axle, y to the
# left, z above the roll axis there; axle: cog, the default, measures x from the CoG and z from
# O, so {axle: cog, z: h} is the CoG). With x_O, z_O its place from O (x_O = b + x at the front),
# its velocity is (u - y r, v + x_O r - z_O p). Outputs always carry sideslip_ref and
# sideslip_cog as well.
sideslip_point: reference
# What cannot be true is caught before the filter sees it (null switches a check off): a steer
# beyond full lock (rad, road wheel), a wheel speed beyond `speed` (m/s) or changing faster than
# wheel_accel x mu g is rejected and the last accepted value held; a reading repeated exactly for
# frozen_after s is taken as missing. Each is counted (/diagnostics, the replay's summary).
input_limits: {steer: 0.7, wheel_accel: 10.0, frozen_after: 1.0, speed: 100.0}
# When the adapted parameters adapt (false: always). Over windows of `window` s, a parameter's
# random walk (its drift) runs only while the window's data alone would determine it at least as
# well as its initial std (times 1/min_information); otherwise the walk is held and its std is
# not widened by its drift (the data still correct it). A parameter that reaches a bound is set
# back to its last settled value and held for bound_hold s; this is reported.
adaptation_gate: {window: 2.0, min_information: 1.0, bound_hold: 10.0}
