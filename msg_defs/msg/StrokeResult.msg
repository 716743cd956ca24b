# What one down-stroke flown on the rig (sim or hardware) achieved, published when the stroke ends.

std_msgs/Header header

# The RollCommand id the flown profile answered (DownstrokeProfile.command_id).
uint32 command_id

# What became of the stroke, one of:
#   "flown"       it ran to its end; the fields below describe it.
#   "interrupted" it was cut short (e-stop, link lost, device restarted, driver deactivated or shut down);
#                 flown_roll is the roll up to the cut (NaN if not measurable), reason says what cut it.
#   "refused"     it was never started: the profile describes no stroke a rig may fly (e.g. a stroke_duration
#                 outside what the planner can produce) or the rig could not take it; reason says why. The roll
#                 fields are NaN.
#   "superseded"  it was waiting in the rig's queue and never started: a newer profile replaced it, or ~/reset or
#                 the e-stop emptied the queue (see the README's "Queueing"); the roll fields are NaN.
string status
# Why a stroke was not "flown" (empty when it was).
string reason

# Roll angles [rad], REP 103 (+ is a right bank), all measured from the body's roll at the stroke start.
# requested: what the command asked for; predicted: what the planner's model said the profile gives;
# flown: what the rig did.
float64 requested_roll
float64 predicted_roll
float64 flown_roll
# flown_roll - predicted_roll [rad]: what the rig's servos and the model mismatch cost.
float64 roll_error

# Body roll rate at the end of the stroke [rad/s] (about zero when the momentum was arrested).
float64 final_roll_rate

# Largest difference between commanded and achieved wing angle over the stroke [rad] (0 with ideal servos).
# NaN where the servos report no position of their own (Pololu Maestro: its positions are the commanded ones) or
# when the stroke was not flown.
float64 max_wing_tracking_error

# The servo model the wings were flown with ("ideal", "lag") or "hardware".
string servo_model

# Setpoints rejected (NaN) or clamped (beyond the wing limits) during this stroke.
uint32 setpoints_rejected
uint32 setpoints_clamped
# Setpoints shortened by the calibrated servo speed limit during this stroke (hardware only; 0 in the sim). Non-zero
# means the servos were sent a slower stroke than planned: lower the planner's max_wing_speed to the calibration's.
uint32 setpoints_rate_limited

# The return stroke after the down-stroke, when the rig flew one (a continuous rig; NaN in the sim's
# trial_from_rest mode or when the stroke was not flown to its end): the roll it added [rad], measured from the end of
# the down-stroke, and the body's roll rate when it ended [rad/s]. A rig that flies a return publishes this result
# when the return has ended.
float64 return_roll
float64 return_roll_rate

# Whether the stroke was played on time: the rig played it on its own clock as planned (the sim; a rig on rig link v3,
# which reports its start and ends on its clock), or every setpoint of it
# (down-stroke and return) went out within the driver's gap budget after the one before (three stream periods, 6 ms
# at the default 500 Hz, on every backend; its /diagnostics say gap_budget_s). false: the host's stream stalled and the servos were sent a bent stroke; the roll
# fields say what that bent stroke did. false also when the stroke never started.
bool timing_ok
# Largest gap between two consecutive setpoints the host sent for this stroke [s], first to last (its return
# included); 0 where the rig played it on its own clock (the sim, a rig on link v3); NaN when the stroke never started.
float64 max_setpoint_gap
