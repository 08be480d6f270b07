# A table period began: sample 0 of period period_index was played at this instant.
#
# header.stamp is the period start in ROS time; start_time_s the same instant on the rig's
# clock (firmware timer, DAQ clock or simulated clock).

std_msgs/Header header

# Count of periods since the rig started playing, 0, 1, ...
int64 period_index

# Start of the period on the rig's clock, s.
float64 start_time_s
