# Actuator force computed by the delayed-resonator controller for one sample.

# Stamp of the command; frame_id names the actuator frame.
std_msgs/Header header

# Index of the DisplacementSample this command answers.
uint64 sample

# Commanded actuator force, N (after saturation, if saturated is true).
float64 u

# Feedback gain used for this command, N/m.
float64 gain

# Feedback delay used for this command, s.
float64 delay

# True if u was clipped to the actuator force limit.
bool saturated

# True if the controller is enabled; when false u is 0 (passive absorber).
bool enabled
