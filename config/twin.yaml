# The digital twin of the lab rig (run_graph --twin, bench/twin.py, docs/twin.md): the real
# firmware ELF in simavr drives the simulated pump of `twin.rig_file`; a simulated DAQ with its
# own clock reads the flowmeter's voltage and the firmware's sync pin. flow_sensor reads it with
# `source: twin` through the same path as the NI DAQ; arduino_bridge talks to the firmware's pty.
/**:
  ros__parameters:
    twin:
      firmware: 1q              # 1q (SSR) or 4q (H-bridge, PP_FOUR_QUADRANT=1)
      rig_file: sim_rig.yaml    # the TRUE plant (config/ or an absolute path)
      speed: 1.0                # simavr at most real time, as the board
    clock:                      # the DAQ's sample clock against the firmware's
      rate_hz: 1000.0
      firmware_clock_error_ppm: 0.0   # Mega resonator: up to +-5000 (0.5 %), crystal: tens
      start_offset_s: 0.00037         # DAQ's first sample after its start, s (phase to the PWM grid)
      wander_ppm: 2.0                 # slow wander of the DAQ's rate, ppm amplitude
      wander_period_s: 600.0
    daq:
      scale_lpm_per_volt: 1.0   # the Transonic's analog output (must match flow_sensor's)
      offset_lpm: 0.0
      sync_high_volts: 5.0      # the Mega's pin 13 high level
      noise_rms_lpm: 0.01       # sensor noise per DAQ sample, l/min rms
      seed: 0
      buffer_samples: 10000     # the DAQ's buffer: 10 s at 1 kHz, then an overrun
