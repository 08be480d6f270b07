# A duty table to play from the next period boundary.
#
# The rig applies clip(duty + offset) to its duty limits, so a table may hold the unclipped
# feed-forward. update_number is the sender's count of tables it has sent (1, 2, ...; 0 =
# unnumbered): a lockstep rig waits at a boundary until the newest table's number equals the
# table_sequence the supervisor's PeriodMetrics name (a restarted supervisor counts from 1).

std_msgs/Header header

# The sender's number of this table, 1, 2, ...; 0 when the sender does not number its tables.
uint32 update_number

# Table sample rate, Hz (one table lasts duty.size / sample_rate_hz seconds).
float64 sample_rate_hz

# Duty per table sample, fraction of the supply within -1..1.
float64[] duty
