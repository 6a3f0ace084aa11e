# ROS 2 parameters of sim_node (package vehicle_source_sim):
#   sim_node --ros-args --params-file config/sim_node.yaml [-p name:=value]
# Every parameter is listed with its default except where noted; unknown names are an error.
# docs/demo.md ("sim_node parameters" in docs/ekf_node.md) is the reference.
# "/**": these parameters apply whatever the node's name or namespace (a launch file may set
# both); a section "sim_node:" or "/<namespace>/sim_node:" below it would override them for that node.
/**:
  ros__parameters:
    scenario: cog_identification  # noise_identification, step_steer, cog_identification, multi_parameter
    seed: 101                     # the experiments' test seed
    duration: 0.0                 # s; 0: the scenario length (10 s here)
    rate: 50.0                    # Hz, T = 1/rate (must match the estimator's filter.T)
    real_time: true               # false: speedup x real time; then publish /clock and run the
    speedup: 5.0                  #   consumers with use_sim_time
    publish_clock: false
    start_time: -1.0              # s since the epoch of the first stamp; < 0: now
    source_config: ''             # source-vehicle YAML; empty: config/source_vehicle.yaml
    perturb: ''                   # e.g. h=0.2,b=0.2: time-varying true parameters
    frame_id: base_link

    wait_for_subscribers: true
    min_subscribers: 1            # on every input topic
    min_ground_truth_subscribers: 0
    match_timeout: 30.0           # s, then start anyway; 0: wait forever
    exit_at_end: true
    end_timeout: 5.0              # s waiting for the ground truth to be acknowledged at the end

    input_queue_depth: 50
    reliable_inputs: false        # inputs are sensor data (best effort) unless true
