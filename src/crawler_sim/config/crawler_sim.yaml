# crawler_sim node parameters (defaults). Declared by the lockstep plant node
# (kac_ros_common/lockstep.py: the node's own) and crawler_sim/config.py (CrawlerConfig, the
# plant; docs/crawler.md explains the model). Read-only unless marked [runtime].
crawler_sim:
  ros__parameters:
    # seed of the first episode's random sources (the reset service reseeds later episodes)
    seed: 0
    # true: the next step only when the command answering the current step has arrived; false: free-running on a wall timer
    lockstep: true
    # free-running: sim seconds per wall second [runtime]
    real_time_factor: 1.0
    # wall time without a valid command after which the plant takes a fail-safe step with its safe command (the tunnel: fans_nominal; the crawler: motors held) and flags the state fail_safe; 0 = never [s] [runtime]
    command_timeout: 10.0
    # start the first episode at startup; false: publish nothing and wait for the reset service (an orchestrator's recorder is ready first)
    autostart: true
    # steps per episode after which the node stops stepping until a reset; 0 = unlimited [runtime]
    max_steps: 0
    # lockstep: wall period at which the current state is published again while its command is awaited (late subscribers, lost answers) [s] [runtime]
    republish_period: 1.0
    # publish /clock (rosgraph_msgs/Clock), one control step of sim time per step
    publish_clock: true
    # rclpy executor: single_threaded (SingleThreadedExecutor; tells each message's publisher,
    # so only the plant's states and the agent's commands are taken) or events (rclpy's
    # EventsExecutor: about 25 % more lockstep steps per second, but it cannot deliver a
    # message's publisher, so that check is off)
    executor: "single_threaded"
    # output topic of the plant's state messages
    state_topic: "/crawler/state"
    # input topic of the plant's commands
    command_topic: "/crawler/motor_command"
    # header.frame_id of the published states
    frame_id: "world"
    # body length, heel to front edge [m]
    body_length: 0.2
    # body height, underside to shoulder joint [m]
    body_height: 0.1
    # arm link length, shoulder to elbow [m]
    arm_length: 0.15
    # hand link length, elbow to tip [m]
    hand_length: 0.1
    # lower arm joint limit, from the body x axis [rad]
    arm_angle_min: -0.5235987755982988
    # upper arm joint limit, from the body x axis [rad]
    arm_angle_max: 0.5235987755982988
    # lower hand joint limit, relative to the arm [rad]
    hand_angle_min: -2.6179938779914944
    # upper hand joint limit, relative to the arm [rad]
    hand_angle_max: 0.0
    # arm joint lattice positions, limits included (increment = range/(levels-1))
    arm_levels: 9
    # hand joint lattice positions, limits included
    hand_levels: 13
    # arm angle after reset (a lattice point) [rad]
    initial_arm_angle: 0.0
    # hand angle after reset (a lattice point) [rad]
    initial_hand_angle: 0.0
    # initial uniform sub-steps per step for contact-event search
    substeps: 8
    # std of Gaussian noise on the reported joint angles [rad] [runtime]
    angle_noise_std: 0.0
    # plant time of one control step [s] [runtime]
    step_duration: 1.0
