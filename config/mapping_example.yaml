# Mapping of a real vehicle's log onto the estimator's inputs (vehicle-estimator replay --mapping,
# vehicle-estimator identify --mapping). Validated when loaded: unknown keys, bad conventions and
# non-numbers are rejected with the valid choices; topics and field paths are checked against the
# bag, naming the topics a bag holds and the fields a type has.
#
# The example vehicle: a ROS IMU driver on /imu/data (sensor_msgs/Imu, REP-103, 100 Hz) at the front
# axle, a second accelerometer at the rear axle, and a CAN bridge publishing vendor messages whose
# packages are not installed here (their definitions are read from the bag):
#   /vehicle/steering_report    vendor_msgs/msg/SteeringReport   (20 Hz; hand-wheel angle, deg, SAE sign)
#   /vehicle/wheel_speed_report vendor_msgs/msg/WheelSpeedReport (50 Hz; rad/s per wheel)
#   /vehicle/odom               nav_msgs/msg/Odometry            (50 Hz; vehicle speed, used when the
#                                                                 wheel speeds drop out)
# `vehicle-estimator bag-info BAG --fields` lists every topic of a bag with its numeric field paths.
#
# Every entry:  value = sign * (scale * raw + offset)   in SI units and REP-103 axes, where sign is
# +1 for REP-103 (= ISO 8855: x forward, y left, z up) and, for SAE J670 (x forward, y right,
# z down), -1 for the quantities that flip with y and z: lateral acceleration, yaw rate, steering
# angle, lateral velocity, sideslip (+1 for longitudinal quantities, roll rate and roll angle).
format: vehicle_estimator/bag_mapping
version: 1
description: example vehicle - ROS IMU driver plus a CAN bridge with vendor message types

convention: REP-103          # default of every entry below; an entry may set its own

time:
  source: header             # header: each message's header.stamp (types without one: log time);
                             # log: the time the recorder received it
  step_on: /imu/data         # the filter steps on this topic's messages, at most once per filter
                             # period T (filter.T of the estimator configuration): a 100 Hz IMU drives
                             # a 50 Hz filter with every second message
  time_jump: 1.0             # s; a topic's stamps going back by this much start a new segment (a looped
                             # or restarted recording): the filter restarts. Smaller steps back and equal
                             # stamps are dropped and counted.
  inputs: interpolate        # steer and wheel speeds at a step: on the line between the samples before
                             # and after it (a 20 Hz steering report held would be 25 ms late on
                             # average); hold: the newest sample at or before the step (for
                             # inputs sent only when they change)
  latency: {}                # topic -> s between measuring a message and its time (stamp or log
                             # time), e.g. {/vehicle/steering_report: 0.03} for a bridge that stamps
                             # on receipt; its messages count that much earlier (0-1 s)

# One entry per sensor of the estimator configuration (names as there). Entries for sensors the
# configuration does not use are ignored, so one mapping serves several sensor sets.
sensors:
  ax_front:
    topic: /imu/data
    field: linear_acceleration.x      # m/s^2, specific force (what an accelerometer measures)
    scale: 1.0
    offset: 0.0                       # m/s^2, added after scaling: minus the sensor's bias (an
                                      # estimated vehicle.bias_*: docs/observer_model.md, "(10) sensors")
    position: {axle: front, x: 0.0, y: 0.0, z: 0.3}   # m; overrides the configuration's sensor entry:
                                      # x ahead of the front axle, y to the left, z above the roll axis
  ay_front:
    topic: /imu/data
    field: linear_acceleration.y
    position: {axle: front, x: 0.0, y: 0.0, z: 0.3}
  roll_rate:
    topic: /imu/data
    field: angular_velocity.x         # rad/s
  yaw_rate:
    topic: /imu/data
    field: angular_velocity.z         # rad/s
  ax_rear:
    topic: /imu/rear/data
    field: linear_acceleration.x
    position: {axle: rear, x: 0.0, y: 0.0, z: 0.5}
  ay_rear:
    topic: /imu/rear/data
    field: linear_acceleration.y
    position: {axle: rear, x: 0.0, y: 0.0, z: 0.5}

inputs:
  steer:                              # front road-wheel angle, rad, positive left
    topic: /vehicle/steering_report
    field: steering_wheel_angle       # hand-wheel angle in degrees, positive clockwise (SAE)
    scale: 0.0010908307824964558      # pi / 180 / 16: degrees -> rad, steering ratio 16
    convention: SAE                   # positive to the right: sign -1
  w:                                  # the observer's wheel-speed input, m/s: the mean of the driven
                                      # wheels given (NaN ones left out); a rear-driven car
                                      # (model.driven_axle: rear) maps rear_left and rear_right
    front_left:
      topic: /vehicle/wheel_speed_report
      field: front_left               # rad/s
      scale: 0.31                     # rolling radius, m
    front_right:
      topic: /vehicle/wheel_speed_report
      field: front_right
      scale: 0.31
    fallback:                         # used at steps where neither wheel is fresh (older than the
      from: vehicle_speed             # configuration's input_timeout) or the two disagree (a wheel
                                      # that locks or spins): the wheels rolling freely
      topic: /vehicle/odom
      field: twist.twist.linear.x     # m/s
  w_free:                             # optional: the other axle's wheels (front drive: the rears), m/s;
                                      # their slip under the brakes is then measured, not inferred
                                      # from vehicle.brake_share_rear (an ABS releases each axle on
                                      # its own); not where its two wheels disagree (one
                                      # locked). Both axles at the same rolling radius.
    rear_left:
      topic: /vehicle/wheel_speed_report
      field: rear_left
      scale: 0.31
    rear_right:
      topic: /vehicle/wheel_speed_report
      field: rear_right
      scale: 0.31
  # A log without wheel speeds: w from the vehicle speed alone, marked as such, so that
  # `identify --config` designs the noise for a w that shows nothing of the drive slip:
  # w: {from: vehicle_speed, topic: /vehicle/odom, field: twist.twist.linear.x}

# Optional: reference measurements for RMS errors (replay) and identification (identify), e.g. from
# an INS. Quantities: u v p r roll sideslip sideslip_cog fz_front_left fz_front_right fz_rear_left
# fz_rear_right. u, v are the body velocity of the reference point on the roll axis below the CoG;
# sideslip is the sideslip angle there, atan2(v, u) (ISO 8855's vehicle sideslip, what an optical
# sensor referred to the vehicle's reference point gives); sideslip_cog the CoG's, with the roll
# term (v - h p). Each is compared with the estimate at the same point. An optical sensor that
# reports its own point's sideslip says where it sits, placed as a sensor is (REP-103, m), and
# is compared with the estimate there (the CSV's sideslip_at_truth):
#   sideslip: {topic: /optical/report, field: angle, scale: 0.017453292519943295,
#              position: {axle: front, x: 0.9, y: -0.5, z: 0.1}}
# truth:
#   u:    {topic: /ins/velocity_body, field: twist.linear.x}
#   v:    {topic: /ins/velocity_body, field: twist.linear.y}
#   p:    {topic: /ins/imu, field: angular_velocity.x}
#   r:    {topic: /ins/imu, field: angular_velocity.z}
#   roll: {topic: /ins/euler, field: vector.x}
# Optional: an estimator_msgs/EstimatedParameters topic with true parameter values (simulator bags).
# true_parameters: /vehicle/true_parameters
