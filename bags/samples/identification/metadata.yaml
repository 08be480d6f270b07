rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 58000000000
  starting_time:
    nanoseconds_since_epoch: 1767225600000000000
  message_count: 2324
  topics_with_message_count:
  - topic_metadata:
      name: /parameters
      type: std_msgs/msg/String
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 1
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
    message_count: 1
  - topic_metadata:
      name: /model
      type: std_msgs/msg/String
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 1
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
    message_count: 1
  - topic_metadata:
      name: /status
      type: std_msgs/msg/String
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 50
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
    message_count: 2
  - topic_metadata:
      name: /flow
      type: std_msgs/msg/Float64MultiArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
    message_count: 1160
  - topic_metadata:
      name: /duty_applied
      type: std_msgs/msg/Float64MultiArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 100
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
    message_count: 1160
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - identification_0.mcap
  files:
  - path: identification_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1767225600000000000
    duration:
      nanoseconds: 58000000000
    message_count: 2324
  custom_data:
    pulsatile_pump.parameters: "programme: identification\nrig.dead_band_duty: 0.01\n\
      rig.gain_drift_fraction: 0.0\nrig.gain_drift_time_constant_s: 600.0\nrig.noise_rms_lpm:\
      \ 0.01\nrig.sample_rate_hz: 1000.0\nrig.seed: 0\nrig.sensor_cutoff_hz: 160.0\n\
      rig.sensor_delay_s: 0.0\nrig.sensor_filter_order: 2\nrig.windkessel_characteristic_impedance_pa_s_per_m3:\
      \ 0.0\nrig.windkessel_compliance_m3_per_pa: 0.0\nrig.windkessel_outflow_pressure_pa:\
      \ 0.0\nrig.windkessel_resistance_pa_s_per_m3: 0.0\nsegments:\n- duration_s:\
      \ 4.0\n  duty: 0.05\n  kind: level\n  start_s: 0.0\n- duration_s: 4.0\n  duty:\
      \ 0.1\n  kind: level\n  start_s: 4.0\n- duration_s: 4.0\n  duty: 0.15\n  kind:\
      \ level\n  start_s: 8.0\n- duration_s: 4.0\n  duty: 0.2\n  kind: level\n  start_s:\
      \ 12.0\n- duration_s: 4.0\n  duty: 0.3\n  kind: level\n  start_s: 16.0\n- duration_s:\
      \ 4.0\n  duty: 0.4\n  kind: level\n  start_s: 20.0\n- duration_s: 4.0\n  duty:\
      \ 0.55\n  kind: level\n  start_s: 24.0\n- duration_s: 4.0\n  duty: 0.75\n  kind:\
      \ level\n  start_s: 28.0\n- duration_s: 4.0\n  duty: 1.0\n  kind: level\n  start_s:\
      \ 32.0\n- duration_s: 4.0\n  duty: 0.3\n  kind: lead_in\n  start_s: 36.0\n-\
      \ duration_s: 1.5\n  duty: 0.33999999999999997\n  kind: step\n  start_s: 40.0\n\
      - duration_s: 1.5\n  duty: 0.3\n  kind: step\n  start_s: 41.5\n- duration_s:\
      \ 1.5\n  duty: 0.26\n  kind: step\n  start_s: 43.0\n- duration_s: 1.5\n  duty:\
      \ 0.3\n  kind: step\n  start_s: 44.5\n- duration_s: 1.5\n  duty: 0.38\n  kind:\
      \ step\n  start_s: 46.0\n- duration_s: 1.5\n  duty: 0.3\n  kind: step\n  start_s:\
      \ 47.5\n- duration_s: 1.5\n  duty: 0.21999999999999997\n  kind: step\n  start_s:\
      \ 49.0\n- duration_s: 1.5\n  duty: 0.3\n  kind: step\n  start_s: 50.5\n- duration_s:\
      \ 1.5\n  duty: 0.45999999999999996\n  kind: step\n  start_s: 52.0\n- duration_s:\
      \ 1.5\n  duty: 0.3\n  kind: step\n  start_s: 53.5\n- duration_s: 1.5\n  duty:\
      \ 0.13999999999999999\n  kind: step\n  start_s: 55.0\n- duration_s: 1.5\n  duty:\
      \ 0.3\n  kind: step\n  start_s: 56.5\n"
  ros_distro: jazzy
