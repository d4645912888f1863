# The default parameter file of the gym task: Pendulum-v1 (the gym plant's default env) with
# the settings of gym_pendulum.yaml (chosen on the tuning seeds, docs/benchmarks.md). For
# another environment use its own file (gym_cartpole.yaml, gym_acrobot.yaml,
# gym_mountaincarcontinuous.yaml) or set profile.env_id and what that env needs.
kac_agent:
  ros__parameters:
    task: gym
    controller: kernel_ac_main
    profile:
      env_id: Pendulum-v1
    critic:
      window: 60
      gamma: 0.9
      sigma: 0.3
    actor:
      alpha: 0.002
      sigma_a: 0.3
      bound: clip
    features:
      per_dim: 7
      width: 0.17
