# State of a Gymnasium environment hosted by gym_sim, after one control step (or a reset).
# Published by gym_sim once per control step. One plant episode (from one reset of the node)
# spans many environment episodes: when the environment terminates or truncates, the state
# says so, the command answering it is not applied, and the next state is the first state of
# the next environment episode (env_step 0, reward 0).

std_msgs/Header header              # stamp: sim time of this step; frame_id: "world"
uint64 episode                      # plant episode counter, incremented by every reset of the node
uint64 step                         # control step within the plant episode (0 = state right after
                                    # the reset); spans environment episodes
float64 plant_time                  # plant time since the plant episode started: step x step duration [s]
string env_id                       # the Gymnasium id of the environment, e.g. "CartPole-v1"

float64[] observation               # Box: the observation flattened (row-major), in the space's
                                    # units; Discrete: one value, the index (the space's start included)
float64 reward                      # reward of the environment step that led to this state; 0 at
                                    # an environment episode's first state
bool terminated                     # the environment reached a terminal state (Gymnasium's terminated)
bool truncated                      # the environment episode was cut short, e.g. by its time limit
                                    # (Gymnasium's truncated)
uint64 env_episode                  # index of the environment episode within the plant episode, 0-based
uint32 env_step                     # environment steps into the current environment episode
                                    # (0 = right after the environment's reset)
float64 env_return                  # undiscounted return of the current environment episode so far;
                                    # at a terminated/truncated state, the whole episode's

bool fail_safe                      # true: no valid command within command_timeout, the safe action ran
uint32 commands_rejected            # invalid commands received since the node started
uint32 commands_ignored             # valid commands not for the awaited step (stale, future, or after
                                    # max_steps) received since the node started; lockstep only
