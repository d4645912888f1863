# Agent parameters for MountainCarContinuous-v0 on the gym task: a Gaussian actor in normalised
# force units ([-1, 1], clipped) on 9^2 RBF features of the scaled position and velocity, the
# main critic (Eq. 27) on a 200-transition window. The env's Box is bounded: no ranges needed.
# Chosen on the tuning seeds 101-103, 20,000 env steps (scripts/benchmark_gym.py --tune;
# docs/benchmarks.md): window 200 over 60, sigma_a 0.5 over 1.0, alpha 0.002 over 0.01.
kac_agent:
  ros__parameters:
    task: gym
    controller: kernel_ac_main
    profile:
      env_id: MountainCarContinuous-v0
    critic:
      window: 200
      gamma: 0.99
      sigma: 0.3
    actor:
      alpha: 0.002
      sigma_a: 0.5
      bound: clip
    features:
      per_dim: 9
      width: 0.125
