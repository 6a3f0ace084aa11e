rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    vehicle_estimator: "T: 0.02\nnoise_std:\n  ax_front: 1.6\n  ax_rear: 1.6\n  ay_front:\
      \ 1.6\n  ay_rear: 1.6\n  roll_rate: 0.1\n  steer: 0.0\n  wheel_speed_fl: 0.0\n\
      \  wheel_speed_fr: 0.0\n  wheel_speed_rl: 0.0\n  wheel_speed_rr: 0.0\n  yaw_rate:\
      \ 0.1\nperturb:\n  b: 0.2\n  h: 0.2\nsamples: 751\nscenario: noise_identification\n\
      seed: 1\nsource: vehicle-estimator sim-to-bag\nstart_ns: 0\ntrue_parameters:\n\
      - b\n- c\n- h\n- h0\n- hf\n- hr\n"
  duration:
    nanoseconds: 15000000000
  files:
  - duration:
      nanoseconds: 15000000000
    message_count: 5257
    path: noise_identification_seed1_h_b_lambda0.2.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 5257
  relative_file_paths:
  - noise_identification_seed1_h_b_lambda0.2.mcap
  ros_distro: jazzy
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 751
    topic_metadata:
      name: /vehicle/accel/front
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  - message_count: 751
    topic_metadata:
      name: /vehicle/accel/rear
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  - message_count: 751
    topic_metadata:
      name: /vehicle/gyro
      offered_qos_profiles: ''
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  - message_count: 751
    topic_metadata:
      name: /vehicle/steer
      offered_qos_profiles: ''
      serialization_format: cdr
      type: estimator_msgs/msg/SteeringAngle
      type_description_hash: RIHS01_b30d4b9551f42b17c32ad74582f1a9eebecccbad3e8bf8c2dc01aad1987b48d3
  - message_count: 751
    topic_metadata:
      name: /vehicle/wheel_speeds
      offered_qos_profiles: ''
      serialization_format: cdr
      type: estimator_msgs/msg/WheelSpeeds
      type_description_hash: RIHS01_419a3a8c2ee5fce63b078ad7b62724a1ea34090c0283bf48fb6d3079ecd87570
  - message_count: 751
    topic_metadata:
      name: /vehicle/ground_truth
      offered_qos_profiles: ''
      serialization_format: cdr
      type: estimator_msgs/msg/VehicleState
      type_description_hash: RIHS01_f3882f98ae98f3d433d48f61e84f5a22e57e5e93e299c07326be79b2b003e11c
  - message_count: 751
    topic_metadata:
      name: /vehicle/true_parameters
      offered_qos_profiles: ''
      serialization_format: cdr
      type: estimator_msgs/msg/EstimatedParameters
      type_description_hash: RIHS01_2f4862bec44a4435eea861bb91f43783ed231c5b4b1349255d8df21876ea29d3
  version: 8
