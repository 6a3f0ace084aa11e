# ROS 2 parameters of ekf_node (package vehicle_estimator):
#   ekf_node --ros-args --params-file config/ekf_node.yaml [-p name:=value]
# Every parameter is listed with its default; unknown names are an error at start-up.
# docs/ros_api.md and docs/ekf_node.md are the reference; times in s, rates in Hz.
# "/**": these parameters apply whatever the node's name or namespace (a launch file may set
# both); a section "ekf_node:" or "/<namespace>/ekf_node:" below it would override them for that node.
/**:
  ros__parameters:
    # Estimator configuration (model, sensors, adapted parameters, noise-matrix file, T):
    # relative paths are looked up in the working directory, then in the source tree.
    config: config/estimator.yaml
    adaptation: true              # parameter adaptation at start (also ~/set_adaptation at run time)

    # Where the inputs come from. A mapping file (the replay's format, see
    # config/mapping_example.yaml) names any message type's topic and field for every sensor,
    # the steering and the wheel speeds, with scale, offset, SAE sign convention, steering ratio,
    # wheel speeds in rad/s, a vehicle-speed fallback and the timing (time.step_on,
    # time.time_jump); the same file replays the car's logs. '': the suite's own topics below.
    mapping: ''
    topics:                       # relative names resolve in the node's namespace (__ns:=/car1:
                                  # /car1/vehicle/accel/front ...); a mapping file's are absolute
      accel_front: vehicle/accel/front
      accel_rear: vehicle/accel/rear
      gyro: vehicle/gyro
      steer: vehicle/steer
      wheel_speeds: vehicle/wheel_speeds
      state: estimator/state
      parameters: estimator/parameters
      tyre_loads: estimator/tyre_loads
      innovations: estimator/innovations
      twist: estimator/twist        # geometry_msgs/TwistWithCovarianceStamped (u, v, p, r of the
                                    # reference point, body frame) for robot_localization etc.; '': off
      diagnostics: /diagnostics
    # Without a mapping file: sensors of the configuration without a standard topic,
    # NAME=TOPIC:FIELD (message type channel_type); empty strings are ignored.
    channels: ['']
    channel_type: sensor_msgs/msg/Imu
    # Without a mapping file: the other axle's wheels of topics.wheel_speeds as w_free, their
    # slip under the brakes measured instead of inferred from vehicle.brake_share_rear (an ABS
    # releases each axle on its own); a mapping file's inputs.w_free does the same.
    free_wheels: false

    # Timing: the replay's rules. Steps on the step topic (the first sensor's, or the mapping's
    # time.step_on), at most one per filter period T; each channel gives its newest sample since
    # the previous step, steer and wheel speed the line between their samples around the step
    # (a mapping's time.inputs: hold: their newest; held for input_timeout).
    sync_timeout: 0.1             # s receive time a step waits for a topic without a message at or
                                  # after it; then it goes without it (counted in sync_timeouts)
    max_pending_samples: 500      # samples a topic keeps while no step uses them
    topic_timeout: 0.5            # s receive time: a silent topic is reported (WARN)
    input_timeout: 0.0            # s measurement time steer / wheel speed are held, then the estimate; 0: config
    stale_timeout: 2.0            # s receive time: a topic silent this long, or no processed sample: ERROR
    jump_threshold: 1.0           # s measurement time: a topic's stamp this far back is a time jump ->
                                  # filter reset (learned parameters kept); less far back, or equal:
                                  # dropped and counted (out of order, duplicate)

    # Learned parameters: loaded at start if the file exists, saved atomically every save_period
    # (steady clock; 0: only at shutdown) and at shutdown. '': no file.
    parameters_file: ''
    save_period: 60.0

    # QoS
    input_reliability: best_effort   # sensor data; or reliable
    input_queue_depth: 200
    output_queue_depth: 200          # outputs are reliable

    publish_rate: 0.0             # Hz measurement time; 0: outputs for every sample
    diagnostics_period: 1.0       # s steady clock
    frame_id: base_link
    # Real-time priority (SCHED_FIFO 1-99) of all the node's threads, so that other work on the
    # machine cannot delay a sample; needs CAP_SYS_NICE or an rtprio limit. 0: default scheduling.
    sched_priority: 0
