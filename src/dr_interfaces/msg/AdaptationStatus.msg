# One decision of the adaptation supervisor: its state, the estimate it used and the
# (gain, delay) pair in force after the decision.

# Supervisor states (dr_adaptation.supervisor.State).
uint8 PASSIVE=0                # before the DR is switched on (g = 0)
uint8 WAITING_STEADY_STATE=1   # waiting for T_c (29) or the steady-state check (30)
uint8 CORRECTING=2             # a correction step was applied at this decision
uint8 HOLDING=3                # pair kept: validity check (31) failed, or no steps left
uint8 HOLDING_NOISE_FLOOR=4    # pair kept: RMS(x_p) below the lower threshold (32)
uint8 INOPERABLE=5             # the step was not a number (no excitation, G^ = 0 or inf)
uint8 CONVERGED=6              # the step became negligible; pair kept, still monitoring
uint8 SAFETY_STOP=7            # divergence detected; the controller is disabled
uint8 OFF=8                    # strategy off: the nominal DR without corrections
uint8 REVERTED=9               # the last step left a larger residual: its pair undone
uint8 MANUAL=10                # a pair set by hand on the controller: adaptation paused

# Why the supervisor looked at the data (dr_adaptation.supervisor.EventKind).
uint8 EVENT_MONITOR=0          # monitoring: safety routine and status, once a window
uint8 EVENT_DR_ON=1            # the nominal DR is switched on
uint8 EVENT_CORRECTION=2       # a correction attempt (checks (30)-(32), step (28))
uint8 EVENT_START=3            # the supervisor (re)started; no data used yet

# Stamp of the decision.
std_msgs/Header header

# Correction step index (0 before the first correction).
uint32 step

# One of the state constants above.
uint8 state

# Human-readable reason for the state (empty if none).
string reason

# Index of the last DisplacementSample the decision used.
uint64 sample

# Sample index at which the supervisor plans its next decision; -1: no further one.
int64 next_event_sample

# One of the EVENT_ constants above.
uint8 event

# True if this decision changed the pair (it applies from sample + 1).
bool pair_changed

# False after a safety stop: the controller outputs zero.
bool enabled

# Estimated absorber stiffness, N/m.
float64 k_hat

# Estimated absorber damping, N s/m.
float64 c_hat

# Correction applied to the stiffness estimate in this step, N/m.
float64 dk

# Correction applied to the damping estimate in this step, N s/m.
float64 dc

# Feedback gain in force after this decision, N/m.
float64 gain

# Feedback delay in force after this decision, s.
float64 delay

# Measured transfer ratio G^ = X_a / X_p at the excitation frequency (eq. 22):
# real and imaginary parts, dimensionless.
float64 g_re
float64 g_im

# RMS of the primary and absorber displacements over the measurement window, m.
float64 rms_x_p
float64 rms_x_a

# Excitation frequency used, Hz (detected from the response, or the nominal one).
float64 frequency_hz

# Standard error of frequency_hz, Hz (tracking; NaN when it is not estimated online).
float64 frequency_std_hz

# Estimated rate of change of the excitation frequency, Hz/s (tracking; NaN when it is
# not estimated online).
float64 frequency_rate_hz_per_s
