# The supervisor's score of one period (the paper's metric, core/metrics.py) and its update.
#
# header.stamp is the period's start in ROS time. period_index -1 announces a controller's
# opening table (no period scored: the metric fields are NaN). Fields a period cannot give
# (an empty period has no error) are NaN. Errors are in % of the reference or l/min, as the
# paper reports them; the names say which.

std_msgs/Header header

# Period counted by the rig (PeriodStart.period_index); -1 = a controller's opening table.
int64 period_index

# Start of the period on the rig's clock, s.
float64 start_time_s

# Mean |error| over the period, % of the reference (10 Hz zero-phase filtered flow).
float64 mean_pct

# Largest |error| over the period, % of the reference.
float64 max_pct

# Time of the largest error within the period, s.
float64 t_max_s

# Root-mean-square error, l/min.
float64 rms_lpm

# Mean flow minus mean reference, l/min.
float64 mean_flow_error_lpm

# Run-to-run offset the controller holds after this period, duty fraction.
float64 offset_duty

# Samples of the period that arrived (of the table's length).
uint32 samples

# Every sample of the period arrived.
bool complete

# The controller learned from this period (every period check passed).
bool learned

# Time the supervisor took to score the period and compute the update, ms.
float64 compute_ms

# DutyTable messages the supervisor has sent once this period's update is out.
uint32 table_sequence

# duty_offset messages the supervisor has sent once this period's update is out.
uint32 offset_sequence
