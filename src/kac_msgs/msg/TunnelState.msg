# State of the road-tunnel ventilation plant after one control step (or after a reset).
# Published by tunnel_sim once per control step; one control step is one second of sim time
# (/clock) and plant_seconds_per_step seconds of tunnel physics.

std_msgs/Header header              # stamp: sim time of this step; frame_id: "tunnel"
uint64 episode                      # episode counter, incremented by every reset
uint64 step                         # control step within the episode (0 = state right after reset)
float64 plant_time                  # tunnel physics time since the episode started [s]
float64 minute_of_day               # plant clock at the end of the step [min since 00:00, 0-1440)
uint8 day_of_week                   # plant clock's weekday at the end of the step (0 = Monday)

float64[] cell_position             # centre of each finite-volume cell along the tube [m]
float64[] co                        # CO concentration in each cell [ppm]
float64 co_peak                     # maximum of co along the tube [ppm]
float64[] pollutant_source          # traffic CO source in each cell during the step [ppm/s]

string[] vehicle_class              # names of the vehicle classes, e.g. ["car", "bus", "truck"]
uint32[] vehicle_count              # vehicles that entered the tube in the step, per class
float64[] vehicle_speed             # mean speed of each class in the step [m/s]

float64 air_velocity                # mean longitudinal air velocity, + = traffic direction [m/s]
uint8 jet_fans_installed            # number of jet fans in the tube
uint8 jet_fans_commanded            # fan count the plant was asked to run in the step
uint8 jet_fans_running              # fans actually running in the step (after the allocator)
uint8 jet_fans_started              # fans switched on at the start of the step
float64 energy                      # electrical energy of the fans in the step [kWh]

bool fail_safe                      # true: no valid command within command_timeout, nominal fans run
uint32 commands_rejected            # invalid commands received since the node started
uint32 commands_ignored             # valid commands not for the awaited step (stale, future, or after
                                    # max_steps) received since the node started; lockstep only
