# The agent on the gym task (any Gymnasium environment hosted by gym_sim): the defaults of
# kac_controller.profiles (task gym) with Pendulum-v1, whose spaces are bounded. Per-environment
# settings: gym_<env>.yaml beside this file.
kac_agent:
  ros__parameters:
    task: gym
    controller: kernel_ac_main
    profile:
      env_id: Pendulum-v1
