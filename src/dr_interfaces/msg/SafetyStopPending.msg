# A safety stop the supervisor has decided and the controller has not yet confirmed.
#
# The supervisor publishes it when it sends the stop to the controller, and again every
# few tenths of a second while the stop is not confirmed (refused, unanswered, asked
# again). It is the controller's evidence that a stop is pending: if its output is still
# on and this message stops coming for the controller's supervisor_timeout (the
# supervisor is gone, or stuck), the controller disables its output itself.

# Stamp of the announcement (the sample's time on the experiment's clock).
std_msgs/Header header

# Sample of the stop decision: the output is to be off from sample + 1.
uint64 sample

# Why the supervisor stops the DR (its decision's reason).
string reason
