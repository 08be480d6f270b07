rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 12000000000
  starting_time:
    nanoseconds_since_epoch: 0
  message_count: 614
  topics_with_message_count:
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
    message_count: 240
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
    message_count: 240
  - topic_metadata:
      name: /period_start
      type: std_msgs/msg/Float64MultiArray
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
      type_description_hash: RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
    message_count: 12
  - topic_metadata:
      name: /reference
      type: std_msgs/msg/Float64MultiArray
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
      type_description_hash: RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
    message_count: 1
  - topic_metadata:
      name: /feedforward_table
      type: std_msgs/msg/Float64MultiArray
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
      type_description_hash: RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
    message_count: 1
  - topic_metadata:
      name: /duty_table
      type: std_msgs/msg/Float64MultiArray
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
      type_description_hash: RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
    message_count: 13
  - topic_metadata:
      name: /duty_offset
      type: std_msgs/msg/Float64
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
      type_description_hash: RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a
    message_count: 1
  - topic_metadata:
      name: /duty_command
      type: std_msgs/msg/Float64
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 10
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
      type_description_hash: RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a
    message_count: 0
  - topic_metadata:
      name: /play_once_table
      type: std_msgs/msg/Float64MultiArray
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
      type_description_hash: RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
    message_count: 0
  - topic_metadata:
      name: /period_metrics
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
    message_count: 13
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
    message_count: 92
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - ilc_0.mcap
  files:
  - path: ilc_0.mcap
    starting_time:
      nanoseconds_since_epoch: 0
    duration:
      nanoseconds: 12000000000
    message_count: 614
  custom_data:
    pulsatile_pump.version: 0.1.0
    pulsatile_pump.namespace: /
    file:model.yaml: "# Default model: the paper identified plant. Replace by running\
      \ identify.\n# Units: u (pump input) and x (virtual flow) in PWM counts, input_full_scale_counts\n\
      # counts = duty 1.0; P(s) = numerator/denominator in s (descending powers, rad/s),\n\
      # from u to x; flow Q = p1_lpm ln(p2_per_count x + p3) + p4_lpm in l/min;\n\
      # actuator duty limits are fractions of the supply; resolution_bits is the PWM\n\
      # resolution the duty is quantised to (8 = analogWrite).\n/**:\n  ros__parameters:\n\
      \    model:\n      name: paper\n      numerator:\n      - 4617.0\n      denominator:\n\
      \      - 1.0\n      - 5.532\n      - 1587.6232\n      - 4632.5599999999995\n\
      \      input_full_scale_counts: 255.0\n      nonlinearity:\n        p1_lpm:\
      \ 0.6\n        p2_per_count: 0.05\n        p3: 1.0\n        p4_lpm: 0.0\n  \
      \    actuator:\n        quadrants: 1\n        duty_min: 0.0\n        duty_max:\
      \ 1.0\n        resolution_bits: 8\n"
    file:fistula_paper.yaml: '# Arterio-venous fistula (proximal arterial side) flow
      waveform of Drost, de Kruif & Newport,

      # "Arduino control of a pulsatile flow rig", Table 1: T = 1 s, N = 4, mean 0.9
      l/min.

      #

      # Why c_1 differs from the printed table: the paper prints c_1 = -0.015 - i.
      Taken literally

      # the first harmonic has an amplitude of 2 l/min, so the flow would swing from
      -1.06 to

      # 2.96 l/min: negative (a one-quadrant gear pump cannot pump backwards) and
      far beyond the

      # 1.5 l/min the pump delivers. The paper also reports a

      # feed-forward that is negative only between about 0.4 and 0.5 s. c_1 = -0.015
      - 0.1i

      # (a dropped "0.1") gives a flow between 0.70 and 1.18 l/min, within the pump,
      and, on the

      # paper''s plant with F(s) at 10 Hz, a feed-forward below zero between 0.42
      and 0.47 s, as the

      # paper reports (its pulsatility index, (max - min)/mean, is 0.53). The literal
      table is kept

      # in the tests, where it must fail the feasibility check.

      #

      # Fourier series Q(t) = sum_{n=-N..N} c_n exp(i 2 pi n t / T), l/min;

      # harmonics_lpm lists c_1..c_N as [real, imag]; c_-n = conj(c_n); c_0 = mean_lpm.

      name: fistula_paper

      description: AV fistula, proximal arterial side (Drost et al., Table 1, c_1
      corrected)

      source: Drost, de Kruif, Newport, Arduino control of a pulsatile flow rig, Table
      1

      period_s: 1.0

      mean_lpm: 0.9

      harmonics_lpm:

      - [-0.015, -0.1]

      - [-0.036, -0.03]

      - [-0.006, 0.0012]

      - [-0.012, 0.0006]

      '
    file:graph_sim.yaml: "# Node parameters of the simulated graph (run_graph --sim,\
      \ launch/sim.launch.py).\n# Given to every node with --params-file together\
      \ with config/model.yaml (model.*) and, for\n# sim_pump, config/sim_rig.yaml\
      \ (the true plant and the rig's unmodelled effects).\n# Names match any namespace\
      \ (/**/node), so the same file serves namespaced rigs.\n/**/sim_pump:\n  ros__parameters:\n\
      \    mode: lockstep            # lockstep: faster than real time, waits for\
      \ each update; realtime\n    block_size: 50            # flow samples per message\
      \ (20 messages/s at 1 kHz)\n    update_timeout_s: 5.0     # lockstep: wall seconds\
      \ to wait for the supervisor's update\n    min_flow_subscribers: 2   # supervisor\
      \ + recorder subscribed before the first sample\n    max_periods: 0        \
      \    # 0 = play until stopped (run_graph sets --periods)\n    publish_clock:\
      \ true\n    analog:                   # simulated Transonic output for flow_sensor\
      \ (source sim)\n      scale_lpm_per_volt: 0.5\n      offset_lpm: 0.1\n     \
      \ sync_pulse_samples: 10\n/**/trajectory_generator:\n  ros__parameters:\n  \
      \  table_rate_hz: 1000.0\n    feedforward:\n      mode: paper             #\
      \ paper: (P F)^-1 with the paper's F(s); inversion when the core has it\n  \
      \    cutoff_hz: 10.0\n      damping: 0.7\n/**/run_to_run_supervisor:\n  ros__parameters:\n\
      \    controller: paper         # paper (feed-forward + run-to-run), inversion\
      \ or ilc (learning)\n    update_mode: auto         # offset for paper mode (table\
      \ once, offset per period), else table\n    ilc:\n      update_delay_periods:\
      \ 0 # lockstep waits for each update; run_graph sets 1 for --mode realtime\n\
      \    table_rate_hz: 1000.0\n    feedforward:\n      mode: paper\n      cutoff_hz:\
      \ 10.0\n      damping: 0.7\n    run_to_run:\n      gamma_counts_per_lpm: 5.0\n\
      /**/bag_recorder:\n  ros__parameters:\n    use_sim_time: true        # bag times\
      \ on the rig's sample clock (/clock from sim_pump)\n    chunk_size_bytes: 32768\n\
      \    flush_period_s: 0.25\n    compression: zstd\n# Used with run_graph --sim-sensor:\
      \ sim_pump puts out the sensor's volts and the sync pulse on\n# sim/analog and\
      \ flow_sensor (source sim) turns them into flow and period_start, as on the\
      \ rig.\n/**/flow_sensor:\n  ros__parameters:\n    source: sim\n    sample_rate_hz:\
      \ 1000.0\n    block_size: 50\n    scale_lpm_per_volt: 0.5   # must match sim_pump\
      \ analog.* below\n    offset_lpm: 0.1\n    sync_threshold_volts: 2.5\n"
    file:sim_rig.yaml: "# Default simulated rig: the paper plant P(s) = 4617/((s+2.932)(s^2+2.6s+1580))\
      \ (Drost et al. eq. 6)\n# and the nonlinearity p = (0.6, 0.05, 1, 0): about\
      \ 1.57 l/min at duty 1.\n# Simulated rig: `plant` is the TRUE plant (not the\
      \ controller's model), `rig` the\n# effects a real rig has and the model lacks.\
      \ Units in the names; see model.py.\n/**:\n  ros__parameters:\n    plant:\n\
      \      name: sim_rig\n      numerator:\n      - 4617.0\n      denominator:\n\
      \      - 1.0\n      - 5.532\n      - 1587.6232\n      - 4632.5599999999995\n\
      \      input_full_scale_counts: 255.0\n      nonlinearity:\n        p1_lpm:\
      \ 0.6\n        p2_per_count: 0.05\n        p3: 1.0\n        p4_lpm: 0.0\n  \
      \    actuator:\n        quadrants: 1\n        duty_min: 0.0\n        duty_max:\
      \ 1.0\n        resolution_bits: 8\n    rig:\n      sample_rate_hz: 1000.0\n\
      \      sensor_cutoff_hz: 160.0\n      sensor_filter_order: 2\n      noise_rms_lpm:\
      \ 0.01\n      dead_band_duty: 0.01\n      gain_drift_fraction: 0.0\n      gain_drift_time_constant_s:\
      \ 600.0\n      seed: 0\n"
  ros_distro: jazzy
