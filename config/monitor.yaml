# Settings of the live monitor (`monitor`), the browser dashboard (`dashboard`) and the HTML
# report (vehicle_estimator.monitor). Validated at start-up; see docs/monitoring.md.
# Times are measurement time (header stamps) unless marked wall time.

# The settled / settling / not-excited verdict of each adapted parameter, over the trailing
# window (documented in vehicle_estimator/monitor/rules.py and docs/monitoring.md):
#   not-excited  excitation index E = max(RMS a_y / min_lateral_accel, RMS steer / min_steer) < 1
#                over the window, or mean speed < min_speed (wins over the two below)
#   settled      sigma / |mean| <= rsd_max  and  |trend over the window| <= max(drift_max * sigma, drift_floor * |mean|)
#   settling     otherwise (also while the window is still filling)
rule:
  window: 10.0                  # s
  min_samples: 10
  rsd_max: 0.15                 # 1-sigma at most 15 % of the value (2-sigma band within +-30 %)
  drift_max: 1.0                # trend over the window at most 1 sigma ...
  drift_floor: 0.01             # ... or at most 1 % of the value
  hysteresis: 1.25              # a settled parameter stays settled until a threshold is exceeded by 25 %
  min_lateral_accel: 0.5        # m/s^2, RMS over the window
  min_steer: 0.0044             # rad (0.25 deg), RMS road-wheel angle over the window
  min_longitudinal_accel: 0.3   # m/s^2, std over the window (for excitation: longitudinal / any)
  min_speed: 3.0                # m/s, mean over the window
  excitation: lateral           # lateral | longitudinal | any | none
  scale: 0.0                    # floor of |mean| in the relative tests (for parameters near zero)

# Per-parameter overrides of any key of `rule`.
parameters:
  m: {excitation: any}          # mass shows in the longitudinal dynamics too
  Ixz: {scale: 50.0}            # kg m^2: can be near zero
  bias_accel_x: {scale: 0.1, excitation: any}   # m/s^2: sensor offsets are near zero
  bias_accel_y: {scale: 0.1}
  bias_gyro_x: {scale: 0.005}   # rad/s
  bias_gyro_z: {scale: 0.005}

evaluate_every: 0.5     # s between verdict evaluations
nis_window: 10.0        # s: mean NIS and its chi-square band over this window
nis_probability: 0.95   # two-sided probability of that band
topic_timeout: 1.0      # s of wall time without messages before a topic is reported silent
history_points: 2000    # points kept per plotted series; beyond, every 2nd is dropped and the stride doubles

# True parameter values (drawn dashed, shown in the tables), e.g. b: 1.1. Also on the command
# line: --truth b=1.1, or --source-config config/source_vehicle.yaml.
truth: {}

dashboard:
  host: 127.0.0.1       # loopback only; use an SSH tunnel to watch from another machine
  port: 5006            # 0: any free port (printed at start)
  update_period: 0.5    # s between pushes of new points to each open page
  plot_height: 190      # px
  columns: 3            # plots per row
