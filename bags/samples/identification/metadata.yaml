rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    pulsatile_pump.parameters: "programme: identification\nrig.dead_band_duty: 0.01\n\
      rig.gain_drift_fraction: 0.0\nrig.gain_drift_time_constant_s: 600.0\nrig.noise_rms_lpm:
      0.01\nrig.sample_rate_hz: 1000.0\nrig.seed: 0\nrig.sensor_cutoff_hz: 160.0\n\
      rig.sensor_delay_s: 0.0\nrig.sensor_filter_order: 2\nsegments:\n- duration_s:
      4.0\n  duty: 0.05\n  kind: level\n  start_s: 0.0\n- duration_s: 4.0\n  duty:
      0.1\n  kind: level\n  start_s: 4.0\n- duration_s: 4.0\n  duty: 0.15\n  kind:
      level\n  start_s: 8.0\n- duration_s: 4.0\n  duty: 0.2\n  kind: level\n  start_s:
      12.0\n- duration_s: 4.0\n  duty: 0.3\n  kind: level\n  start_s: 16.0\n- duration_s:
      4.0\n  duty: 0.4\n  kind: level\n  start_s: 20.0\n- duration_s: 4.0\n  duty:
      0.55\n  kind: level\n  start_s: 24.0\n- duration_s: 4.0\n  duty: 0.75\n  kind:
      level\n  start_s: 28.0\n- duration_s: 4.0\n  duty: 1.0\n  kind: level\n  start_s:
      32.0\n- duration_s: 4.0\n  duty: 0.3\n  kind: lead_in\n  start_s: 36.0\n- duration_s:
      1.5\n  duty: 0.33999999999999997\n  kind: step\n  start_s: 40.0\n- duration_s:
      1.5\n  duty: 0.3\n  kind: step\n  start_s: 41.5\n- duration_s: 1.5\n  duty:
      0.26\n  kind: step\n  start_s: 43.0\n- duration_s: 1.5\n  duty: 0.3\n  kind:
      step\n  start_s: 44.5\n- duration_s: 1.5\n  duty: 0.38\n  kind: step\n  start_s:
      46.0\n- duration_s: 1.5\n  duty: 0.3\n  kind: step\n  start_s: 47.5\n- duration_s:
      1.5\n  duty: 0.21999999999999997\n  kind: step\n  start_s: 49.0\n- duration_s:
      1.5\n  duty: 0.3\n  kind: step\n  start_s: 50.5\n- duration_s: 1.5\n  duty:
      0.45999999999999996\n  kind: step\n  start_s: 52.0\n- duration_s: 1.5\n  duty:
      0.3\n  kind: step\n  start_s: 53.5\n- duration_s: 1.5\n  duty: 0.13999999999999999\n\
      \  kind: step\n  start_s: 55.0\n- duration_s: 1.5\n  duty: 0.3\n  kind: step\n\
      \  start_s: 56.5\n"
  duration:
    nanoseconds: 58000000000
  files:
  - duration:
      nanoseconds: 58000000000
    message_count: 2324
    path: identification.mcap
    starting_time:
      nanoseconds_since_epoch: 1767225600000000000
  message_count: 2324
  relative_file_paths:
  - identification.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1767225600000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 1
    topic_metadata:
      name: /parameters
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 1
        durability: transient_local
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  - message_count: 1
    topic_metadata:
      name: /model
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 1
        durability: transient_local
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  - message_count: 2
    topic_metadata:
      name: /status
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 50
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  - message_count: 1160
    topic_metadata:
      name: /flow
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 100
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/Float64MultiArray
      type_description_hash: 
        RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
  - message_count: 1160
    topic_metadata:
      name: /duty_applied
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 100
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/Float64MultiArray
      type_description_hash: 
        RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
  version: 9
