# What the supervisor's controller is doing: which law, how far it has learned, whether the
# model it was given matches the rig.

uint8 MODEL_MATCH_UNKNOWN=0
uint8 MODEL_MATCH_OK=1
uint8 MODEL_MATCH_OFF=2

std_msgs/Header header

# Controller (paper, inversion, ilc) and how its updates go out (offset or table).
string controller
string update_mode

# Periods scored, learned from, and not learned from (a check refused them).
uint32 periods_done
uint32 periods_learned
uint32 periods_skipped

# Run-to-run offset the controller holds, duty fraction.
float64 offset_duty

# The controller's own figures (its state()), name beside value, units in the names.
string[] detail_names
float64[] detail_values

# Does the model match the rig (MODEL_MATCH_*), and what is off (empty when it
# matches). Last, so an empty detail list never ends the message: rosbags refuses the 4 padding
# bytes Fast CDR writes after an empty float64[] at a message's end.
uint8 model_match
string model_advice
