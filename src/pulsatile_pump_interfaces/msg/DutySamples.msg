# A block of duty samples the rig actually applied (after its limits and PWM steps).
#
# Same timing as FlowSamples: header.stamp is the ROS time of the first sample, rig_time_s
# the same instant on the rig's clock.

std_msgs/Header header

# Rig-clock time of the first sample, s.
float64 rig_time_s

# Time between two samples, s.
float64 sample_period_s

# Index of the first sample on the rig's sample counter.
uint64 first_sample_index

# Duty applied per sample, fraction of the supply (0..1 one quadrant, -1..1 four quadrants).
float64[] duty
