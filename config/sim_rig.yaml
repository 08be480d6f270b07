# Default simulated rig: the paper plant P(s) = 4617/((s+2.932)(s^2+2.6s+1580)) (Drost et al. eq. 6)
# and the nonlinearity p = (0.6, 0.05, 1, 0): about 1.57 l/min at duty 1.
# Simulated rig: `plant` is the TRUE plant (not the controller's model), `rig` the
# effects a real rig has and the model lacks. Units in the names; see model.py.
/**:
  ros__parameters:
    plant:
      name: sim_rig
      numerator:
      - 4617.0
      denominator:
      - 1.0
      - 5.532
      - 1587.6232
      - 4632.5599999999995
      input_full_scale_counts: 255.0
      nonlinearity:
        p1_lpm: 0.6
        p2_per_count: 0.05
        p3: 1.0
        p4_lpm: 0.0
      actuator:
        quadrants: 1
        duty_min: 0.0
        duty_max: 1.0
        resolution_bits: 8
    rig:
      sample_rate_hz: 1000.0
      sensor_cutoff_hz: 160.0
      sensor_filter_order: 2
      noise_rms_lpm: 0.01
      dead_band_duty: 0.01
      gain_drift_fraction: 0.0
      gain_drift_time_constant_s: 600.0
      seed: 0
      # downstream load (core/windkessel.py): a mock loop at 0.9 l/min and about 100 mmHg,
      # R C = 1.5 s; published as pressure/downstream (sensor_msgs/FluidPressure). The pump is a
      # flow source here: the pressure does not act back on the flow.
      windkessel_resistance_pa_s_per_m3: 8.9e+8
      windkessel_compliance_m3_per_pa: 1.7e-9
