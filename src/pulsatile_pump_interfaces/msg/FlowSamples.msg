# A block of flow samples taken at a fixed sample period (REP 103: m^3/s, s).
#
# header.stamp is the ROS time of the first sample: the rig's sample clock mapped to ROS time
# (wall clock on a real rig, /clock on the simulated one). header.frame_id names the sensor.
# rig_time_s keeps the same instant on the rig's own clock (the clock periods are cut on), so
# every message carries the mapping between the two clocks.

std_msgs/Header header

# Rig-clock time of the first sample, s.
float64 rig_time_s

# Time between two samples, s (1 / sample rate).
float64 sample_period_s

# Index of the first sample on the rig's sample counter; a gap between blocks shows as a jump.
uint64 first_sample_index

# Flow per sample, m^3/s (1 l/min = 1/60000 m^3/s).
float64[] flow_m3_per_s
