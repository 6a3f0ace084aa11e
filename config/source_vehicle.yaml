# Source ("reference") vehicle of the simulator in src/vehicle_source_sim.
# Every parameter: value (SI units, angles in rad), unit, one-line description.
# Loaded with vehicle_source_sim.load_config(path); unknown keys or wrong units are errors.
# Defaults: Table 1 of the paper where it gives a value; the rest are documented choices
# for a small front-wheel-drive car (docs/source_model.md).

vehicle:
  # --- Mass and inertia (whole vehicle, about the CoG)
  m: {value: 830.0, unit: "kg", description: "total vehicle mass (all of it in the rigid body; wheels massless vertically)"}
  Ixx: {value: 600.0, unit: "kg m^2", description: "roll moment of inertia about the CoG"}
  Iyy: {value: 1100.0, unit: "kg m^2", description: "pitch moment of inertia about the CoG (not in Table 1: m * (1.15 m)^2)"}
  Izz: {value: 1300.0, unit: "kg m^2", description: "yaw moment of inertia about the CoG"}
  Ixz: {value: 80.0, unit: "kg m^2", description: "roll/yaw product of inertia, paper's sign: REP-103 tensor [[Ixx,0,Ixz],[0,Iyy,0],[Ixz,0,Izz]]"}
  # --- Geometry (REP-103 body axes; heights above the level road at static ride height)
  b: {value: 1.1, unit: "m", description: "CoG to front axle, longitudinal"}
  c: {value: 1.4, unit: "m", description: "CoG to rear axle, longitudinal"}
  tf: {value: 1.5, unit: "m", description: "front track"}
  tr: {value: 1.5, unit: "m", description: "rear track"}
  h_cg: {value: 0.647, unit: "m", description: "CoG height above ground at static ride height (Table 1: h + h0)"}
  h_rc_f: {value: 0.197, unit: "m", description: "front force-based roll-centre height above ground (Table 1: h + h0 - hf)"}
  h_rc_r: {value: 0.397, unit: "m", description: "rear force-based roll-centre height above ground (Table 1: h + h0 - hr)"}
  sv_slope_f: {value: 0.05, unit: "-", description: "front side-view force-line slope (wheel centre to pitch centre): anti-lift"}
  sv_slope_r: {value: 0.05, unit: "-", description: "rear side-view force-line slope (wheel centre to pitch centre): anti-squat"}
  # --- Suspension: spring + damper per corner, anti-roll bar per axle (ARB = K - k t^2/2)
  k_spring_f: {value: 18000.0, unit: "N/m", description: "front spring wheel rate per corner (ride frequency ~1.40 Hz)"}
  k_spring_r: {value: 16000.0, unit: "N/m", description: "rear spring wheel rate per corner (ride frequency ~1.49 Hz)"}
  Kf: {value: 34000.0, unit: "N m/rad", description: "front total roll stiffness: springs k_spring_f*tf^2/2 + anti-roll bar"}
  Kr: {value: 22500.0, unit: "N m/rad", description: "rear total roll stiffness: springs k_spring_r*tr^2/2 + anti-roll bar"}
  Bf: {value: 1700.0, unit: "N m s/rad", description: "front roll damping: damper wheel rate 2*Bf/tf^2 per corner"}
  Br: {value: 1700.0, unit: "N m s/rad", description: "rear roll damping: damper wheel rate 2*Br/tr^2 per corner"}
  camber_static_f: {value: -0.017453292519943295, unit: "rad", description: "front static camber (ISO: positive = top of wheel leaning outboard)"}
  camber_static_r: {value: -0.026179938779914945, unit: "rad", description: "rear static camber (ISO: positive = top of wheel leaning outboard)"}
  camber_gain_f: {value: 0.7, unit: "rad/rad", description: "front camber change relative to road per body roll (1: wheel tilts with body)"}
  camber_gain_r: {value: 0.5, unit: "rad/rad", description: "rear camber change relative to road per body roll (1: wheel tilts with body)"}
  roll_steer_f: {value: 0.0, unit: "rad/rad", description: "front roll steer: road-wheel steer (positive left) per body roll"}
  roll_steer_r: {value: 0.0, unit: "rad/rad", description: "rear roll steer: road-wheel steer (positive left) per body roll"}
  # --- Wheels, front-wheel-drive driveline, rolling resistance
  R_f: {value: 0.29, unit: "m", description: "front tyre rolling radius (wheel_speed = omega * R)"}
  R_r: {value: 0.29, unit: "m", description: "rear tyre rolling radius"}
  Iw_f: {value: 0.9, unit: "kg m^2", description: "front wheel spin inertia (wheel, tyre, brake disc, half shaft share)"}
  Iw_r: {value: 0.7, unit: "kg m^2", description: "rear wheel spin inertia"}
  T_max: {value: 600.0, unit: "N m", description: "total drive torque at the driven wheels at full throttle (open differentials)"}
  tau_drive: {value: 0.1, unit: "s", description: "first-order lag of the drive torque behind its demand"}
  drive_split: {value: 1.0, unit: "-", description: "share of the drive torque on the front axle (1: front drive, 0: rear drive), left/right equal"}
  brake_balance: {value: 0.8, unit: "-", description: "share of the brake torque on the front axle, left/right equal (front locks first)"}
  f_rr: {value: 0.015, unit: "-", description: "rolling resistance coefficient (moment f_rr * Fz * R on each wheel)"}
  v_rr: {value: 0.5, unit: "m/s", description: "speed scale of the tanh regularisation of rolling resistance at standstill"}
  # --- Aerodynamic drag
  rho_air: {value: 1.2, unit: "kg/m^3", description: "air density"}
  Cd: {value: 0.36, unit: "-", description: "aerodynamic drag coefficient"}
  A_front: {value: 1.9, unit: "m^2", description: "frontal area"}
  h_aero: {value: 0.5, unit: "m", description: "height above ground of the line of action of the drag force"}
  Cl: {value: 0.0, unit: "-", description: "aerodynamic downforce coefficient (on A_front; positive pressing the car down, 0: no downforce)"}
  aero_balance: {value: 0.5, unit: "-", description: "the front axle's share of the downforce"}
  # --- Tyres: normalised combined-slip magic formula on a friction ellipse (per tyre, at its static load Fz0)
  C_alpha: {value: 35000.0, unit: "N/rad", description: "cornering stiffness of each tyre at its static load (slope B*C*D*C_alpha); the rear tyres: C_alpha_rear_ratio times it"}
  C_alpha_rear_ratio: {value: 1.0, unit: "-", description: "rear tyres' cornering stiffness over the front tyres'"}
  K_x: {value: 35000.0, unit: "N", description: "longitudinal slip stiffness of each tyre at its static load (proportional to Fz)"}
  mu: {value: 1.0, unit: "-", description: "peak lateral friction coefficient at static load and zero camber"}
  B_y: {value: 0.714, unit: "-", description: "lateral magic-formula stiffness factor of the normalised slip"}
  C_y: {value: 1.4, unit: "-", description: "lateral magic-formula shape factor"}
  D_y: {value: 1.0, unit: "-", description: "lateral magic-formula peak factor (of mu Fz)"}
  E_y: {value: -0.2, unit: "-", description: "lateral magic-formula curvature factor"}
  B_x: {value: 0.606, unit: "-", description: "longitudinal magic-formula stiffness factor (B_x*C_x*D_x = 1)"}
  C_x: {value: 1.65, unit: "-", description: "longitudinal magic-formula shape factor"}
  D_x: {value: 1.0, unit: "-", description: "longitudinal magic-formula peak factor (of mu_x Fz)"}
  E_x: {value: -0.3, unit: "-", description: "longitudinal magic-formula curvature factor"}
  mu_x_ratio: {value: 1.05, unit: "-", description: "longitudinal / lateral friction (axes of the friction ellipse)"}
  cs_peak_load: {value: 2.0, unit: "-", description: "load Fz/Fz0 at which cornering stiffness peaks: C_alpha*sin(2 atan(z/zp))/sin(2 atan(1/zp))"}
  mu_load_exp: {value: 0.1, unit: "-", description: "load sensitivity of friction: mu(Fz) = mu * (Fz/Fz0)^(-mu_load_exp)"}
  camber_thrust: {value: 0.08, unit: "rad/rad", description: "camber thrust: equivalent slip angle per rad of wheel lean (C_gamma/C_alpha)"}
  mu_camber: {value: 4.0, unit: "1/rad^2", description: "camber friction loss: mu * (1 - mu_camber * camber^2)"}
  # --- Environment and low-speed regularisation
  g: {value: 9.81, unit: "m/s^2", description: "gravitational acceleration"}
  v_reg_long: {value: 5.0, unit: "m/s", description: "slip-ratio denominator regularisation: |Vx| above it, (Vx^2+v^2)/(2v) below"}
  v_reg_lat: {value: 1.0, unit: "m/s", description: "slip-angle denominator regularisation: |Vx| above it, (Vx^2+v^2)/(2v) below"}

# Accelerometer pairs (one longitudinal + one lateral each), fixed to the body: dx ahead of the
# axle, y to the left, dz above that axle's roll centre (paper: 0.3 m front, 0.5 m rear).
sensors:
  front_dx: {value: 0.0, unit: "m", description: "front pair: distance ahead of the front axle"}
  front_y: {value: 0.0, unit: "m", description: "front pair: offset to the left of the centre line"}
  front_dz: {value: 0.3, unit: "m", description: "front pair: height above the front roll centre"}
  rear_dx: {value: 0.0, unit: "m", description: "rear pair: distance ahead of the rear axle"}
  rear_y: {value: 0.0, unit: "m", description: "rear pair: offset to the left of the centre line"}
  rear_dz: {value: 0.5, unit: "m", description: "rear pair: height above the rear roll centre"}

# Measurement noise: standard deviation of independent Gaussian noise per sensor (paper eq. 11:
# 8 * rho, rho = 0.2, on the accelerometers; gyros 20 % of 0.5 rad/s). Set rho: to scale all four
# accelerometers at once (explicit entries below it override).
noise:
  ax_front: {value: 1.6, unit: "m/s^2", description: "front longitudinal accelerometer"}
  ay_front: {value: 1.6, unit: "m/s^2", description: "front lateral accelerometer"}
  ax_rear: {value: 1.6, unit: "m/s^2", description: "rear longitudinal accelerometer"}
  ay_rear: {value: 1.6, unit: "m/s^2", description: "rear lateral accelerometer"}
  roll_rate: {value: 0.1, unit: "rad/s", description: "roll-rate gyro"}
  yaw_rate: {value: 0.1, unit: "rad/s", description: "yaw-rate gyro"}
  steer: {value: 0.0, unit: "rad", description: "steer angle sensor"}
  wheel_speed_fl: {value: 0.0, unit: "m/s", description: "wheel speed, front left"}
  wheel_speed_fr: {value: 0.0, unit: "m/s", description: "wheel speed, front right"}
  wheel_speed_rl: {value: 0.0, unit: "m/s", description: "wheel speed, rear left"}
  wheel_speed_rr: {value: 0.0, unit: "m/s", description: "wheel speed, rear right"}
