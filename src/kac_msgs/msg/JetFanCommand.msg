# Number of jet fans the tunnel should run in the next control step.
# The plant's allocator decides which fans; the controller only sets the count.

std_msgs/Header header              # stamp: sim time the command was computed at
uint64 step                         # TunnelState.step this command answers (lockstep pairing)
float64 fan_count                   # fans to run; a whole number in [0, jet_fans_installed] [-]
                                    # (float so that NaN and fractions can be detected and rejected)
