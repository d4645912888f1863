# gym_sim node parameters (defaults). Declared by the lockstep plant node
# (kac_ros_common/lockstep.py: the node's own) and gym_sim/config.py (GymConfig, the plant;
# docs/gym_plant.md explains the episodes, the fail-safe and the seed stream). Read-only
# unless marked [runtime]. Floats must be written as floats (1.0, not 1).
gym_sim:
  ros__parameters:
    # --- node
    # seed of the first episode's random sources (the reset service reseeds later episodes)
    seed: 0
    # true: the next step only when the command answering the current step has arrived; false: free-running on a wall timer
    lockstep: true
    # free-running: sim seconds per wall second [runtime]
    real_time_factor: 1.0
    # wall time without a valid command after which the plant takes a fail-safe step with its safe command and flags the state fail_safe; 0 = never [s] [runtime]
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
    state_topic: "/gym/state"
    # input topic of the plant's commands
    command_topic: "/gym/command"
    # header.frame_id of the published states
    frame_id: "world"
    # --- plant (read-only: the environment is built from them)
    # Gymnasium id of the hosted environment (a key of gymnasium.registry), or 'module:EnvId' to import the module that registers it first (Gymnasium's own convention, for environments of your own)
    env_id: "CartPole-v1"
    # keyword arguments of gymnasium.make for the environment, a JSON object (e.g. '{"g": 9.81}' for Pendulum-v1)
    env_kwargs: "{}"
    # environment steps after which an environment episode is truncated; 0 = the environment's registered limit (none if it has none) [steps]
    max_episode_steps: 0
    # the fail-safe action (Box: the action flattened, e.g. [0.5]; Discrete: the index, e.g. [1.0]; floats, as for every float list); empty = the per-space default: Box 0 clipped into the bounds, Discrete the space's start
    safe_action: []
    # sim time (/clock and plant_time) of one control step; 0 = the environment's own: its dt (Pendulum-v1 0.05 s, Acrobot-v1 0.2 s, MuJoCo frame_skip x timestep), else 1 / metadata['render_fps'] (CartPole-v1 0.02 s), else 1 s [s]
    step_duration: 0.0
