# State of the two-link crawling robot after one control step (or after a reset).
# Published by crawler_sim once per control step (one second of sim time).

std_msgs/Header header              # stamp: sim time of this step; frame_id: "world"
uint64 episode                      # episode counter, incremented by every reset
uint64 step                         # control step within the episode (0 = state right after reset)
float64 plant_time                  # plant time since the episode started [s]

float64[] joint_angle               # [arm joint, hand joint] as measured (noise included) [rad]
float64[] joint_angle_normalized    # the same, piecewise-linearly scaled to [0, 1] [-]
float64 body_position               # forward position of the body's reference point [m]
float64 displacement                # forward displacement of the body in the step [m]
float64 tip_x                       # tip position relative to the body reference point [m]
float64 tip_z                       # tip height above the ground [m]
bool tip_contact                    # true: the tip touches the ground at the end of the step

bool fail_safe                      # true: no valid command within command_timeout, motors held
uint32 commands_rejected            # invalid commands received since the node started
uint32 commands_ignored             # valid commands not for the awaited step (stale, future, or after
                                    # max_steps) received since the node started; lockstep only
