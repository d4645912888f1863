# Action for the next control step of the Gymnasium environment hosted by gym_sim.

std_msgs/Header header              # stamp: sim time the command was computed at
uint64 step                         # GymState.step this command answers (lockstep pairing)
float64[] action                    # Box: the action flattened (row-major), each value within the
                                    # space's bounds; Discrete: one value, the index, a whole number in
                                    # [start, start + n - 1]; any other size or value is rejected
