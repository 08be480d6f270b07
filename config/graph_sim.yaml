# Node parameters of the simulated graph (run_graph --sim, launch/sim.launch.py).
# Given to every node with --params-file together with config/model.yaml (model.*) and, for
# sim_pump, config/sim_rig.yaml (the true plant and the rig's unmodelled effects).
# Names match any namespace (/**/node), so the same file serves namespaced rigs.
/**/sim_pump:
  ros__parameters:
    mode: lockstep            # lockstep: faster than real time, waits for each update; realtime
    block_size: 50            # flow samples per message (20 messages/s at 1 kHz)
    update_timeout_s: 5.0     # lockstep: wall seconds to wait for the supervisor's update
    min_flow_subscribers: 2   # supervisor + recorder subscribed before the first sample
    max_periods: 0            # 0 = play until stopped (run_graph sets --periods)
    publish_clock: true
    analog:                   # simulated Transonic output for flow_sensor (source sim)
      scale_lpm_per_volt: 0.5
      offset_lpm: 0.1
      sync_pulse_samples: 10
/**/trajectory_generator:
  ros__parameters:
    table_rate_hz: 1000.0
    feedforward:
      mode: paper             # paper: (P F)^-1 with the paper's F(s); inversion when the core has it
      cutoff_hz: 10.0
      damping: 0.7
/**/run_to_run_supervisor:
  ros__parameters:
    controller: paper         # paper (feed-forward + run-to-run), inversion or ilc (learning)
    update_mode: auto         # offset for paper mode (table once, offset per period), else table
    ilc:
      update_delay_periods: 0 # lockstep waits for each update; run_graph sets 1 for --mode realtime
    table_rate_hz: 1000.0
    feedforward:
      mode: paper
      cutoff_hz: 10.0
      damping: 0.7
    run_to_run:
      gamma_counts_per_lpm: 5.0
    model_refinement:
      enabled: true           # ILC: refine the model while running (test and rebuild in a worker: docs/control.md)
/**/bag_recorder:
  ros__parameters:
    use_sim_time: true        # bag times on the rig's sample clock (/clock from sim_pump)
    chunk_size_bytes: 32768
    flush_period_s: 0.25
    compression: zstd
# Used with run_graph --sim-sensor: sim_pump puts out the sensor's volts and the sync pulse on
# sim/analog and flow_sensor (source sim) turns them into flow and period_start, as on the rig.
/**/flow_sensor:
  ros__parameters:
    use_sim_time: true        # its rig clock maps onto sim_pump's /clock (stamps on the run's date)
    source: sim
    sample_rate_hz: 1000.0
    block_size: 50
    scale_lpm_per_volt: 0.5   # must match sim_pump analog.* below
    offset_lpm: 0.1
    sync_threshold_volts: 2.5
