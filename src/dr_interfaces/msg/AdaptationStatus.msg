# One decision of the adaptation supervisor: its state, the estimate it used and the
# (gain, delay) pair in force after the decision.

# Supervisor states.
uint8 PASSIVE=0                # controller disabled, absorber acts passively
uint8 WAITING_STEADY_STATE=1   # waiting for the response to settle before measuring
uint8 CORRECTING=2             # a correction step of the pair is being applied
uint8 HOLDING=3                # pair kept; measurement gave no reason to change it
uint8 HOLDING_NOISE_FLOOR=4    # pair kept; response below the noise floor
uint8 INOPERABLE=5             # adaptation cannot operate (see reason)
uint8 CONVERGED=6              # correction below tolerance; pair kept
uint8 SAFETY_STOP=7            # controller disabled by a safety check
uint8 OFF=8                    # supervisor switched off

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

# Sample index at which the supervisor plans its next decision.
uint64 next_event_sample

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
