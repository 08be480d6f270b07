# Node parameters of the real rig's graph (run_graph --rig, launch/rig.launch.py): the
# Arduino bridge and the DAQ flow sensor take the place of sim_pump. config/model.yaml gives
# model.* (run identify first). Names match any namespace (/**/node).
/**/flow_sensor:
  ros__parameters:
    source: daq
    device_channel: Dev1/ai0
    sample_rate_hz: 1000.0
    block_size: 50
    scale_lpm_per_volt: 1.0   # calibrate: Transonic TS410 analog output, l/min per volt
    offset_lpm: 0.0
    # One clock of periods per rig: wire the Arduino's sync pin (13) to a second DAQ input
    # (here Dev1/ai1): periods are cut on the DAQ clock, the clock the flow samples carry, and the
    # bridge's firmware-clock events stay off (arduino_bridge.publish_period_start: false).
    # Measured in the twin (docs/twin.md): cut on the firmware's clock instead, every period is
    # off by the offset between the two clocks' origins (30-40 % error); run_graph refuses it.
    sync_channel: Dev1/ai1
/**/trajectory_generator:
  ros__parameters:
    table_rate_hz: 1000.0
    feedforward:
      mode: paper
/**/run_to_run_supervisor:
  ros__parameters:
    controller: paper
    update_mode: auto
    ilc:
      update_delay_periods: 1  # the Arduino does not wait: an update lands one boundary later
    table_rate_hz: 1000.0
    feedforward:
      mode: paper
    run_to_run:
      gamma_counts_per_lpm: 5.0
    model_refinement:
      enabled: true           # ILC: refine the model while running (test and rebuild in a worker: docs/control.md)
/**/bag_recorder:
  ros__parameters:
    use_sim_time: false
    flush_period_s: 0.25
/**/arduino_bridge:
  ros__parameters:
    port: /dev/ttyACM0
    table_rate_hz: 1000.0
    duty_min: 0.0
    duty_max: 1.0              # lower it to what the phantom can take (the firmware enforces it)
    heartbeat_timeout_s: 0.5
    publish_period_start: false  # periods come from flow_sensor's sync channel (see above)
