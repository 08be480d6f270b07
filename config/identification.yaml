# Identification programme and fits (pulsatile_pump identify; issue 3).
# Duty levels are fractions of the supply (255 PWM counts = 1.0), holds in seconds, flow in l/min.
# staircase: 9 steady-state levels, each held until settled (min_hold_s .. max_hold_s on the
#   simulated rig; table_hold_s each when played as one table through play_once_table), the
#   mean taken over average_s after settling; weights of the log-map fit (Drost et al.).
# settling: two consecutive window_s means within tolerance_lpm or noise_sigmas standard errors.
# steps: up, back, down, back around base_duty for each amplitude, each held hold_s; then prbs_s of
#   a pseudo-random binary sequence (bits of prbs_bit_s) between base_duty +- the largest amplitude
#   (0 = none, the paper's programme and the API's default).
# dynamics: candidate transfer functions (poles[i], zeros[i]); the one with the least criterion (bic or
#   aic) is chosen; candidates within strong_evidence of it are reported as not told apart.
/**:
  ros__parameters:
    identification:
      staircase:
        levels_duty:
        - 0.05
        - 0.1
        - 0.15
        - 0.2
        - 0.3
        - 0.4
        - 0.55
        - 0.75
        - 1.0
        weights:
        - 0.5
        - 0.5
        - 1.0
        - 1.0
        - 5.0
        - 5.0
        - 1.0
        - 1.0
        - 1.0
        min_hold_s: 1.5
        max_hold_s: 10.0
        table_hold_s: 4.0
        average_s: 1.0
        max_rms_residual_lpm: 0.02
      settling:
        window_s: 0.5
        tolerance_lpm: 0.001
        noise_sigmas: 3.0
      steps:
        base_duty: 0.3
        amplitudes_duty:
        - 0.04
        - 0.08
        - 0.16
        hold_s: 1.5
        prbs_s: 8.0
        prbs_bit_s: 0.02
      dynamics:
        max_relative_std: 0.25
        candidate_poles:
        - 1
        - 2
        - 3
        - 3
        - 4
        candidate_zeros:
        - 0
        - 0
        - 0
        - 1
        - 0
        criterion: bic
        strong_evidence: 6.0
        max_evaluations: 200
