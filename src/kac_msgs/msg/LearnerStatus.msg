# What the agent did in one control step; published by kac_controller's agent node.

std_msgs/Header header              # stamp: sim time of the plant state the agent acted on
uint64 episode                      # plant episode counter of that state
uint64 step                         # plant step the agent acted on
string controller                   # controller kind, e.g. "kernel_ac_main", "pi", "fixed"

float64 reward                      # reward r_t received for the previous action [-]
float64 td_error                    # TD_t = r_t + gamma V(s_{t+1}) - V(s_t) (Eq. 44), NaN if none [-]
float64 value                       # critic estimate V(s_{t+1}) of the state just observed [-]
float64[] state                     # normalised state s_{t+1} the agent acted on [-]
float64[] action_sample             # raw action sample (unrounded Gaussian, or Gibbs index) [-]
float64[] action_applied            # action sent to the plant (fan count, motor directions) [-]

float64 critic_solve_time           # wall time of the critic update in this step [s]
uint32 window_fill                  # transitions in the critic's sliding window [-]
uint32 window_size                  # capacity N of the window [-]
uint32 states_rejected              # invalid plant messages rejected since start [-]
uint32 solve_failures               # critic solves that failed (last good solution kept) [-]
bool learning                       # false when learning is paused or the controller does not learn
