# Agent parameters for Pendulum-v1 on the gym task: a Gaussian actor in normalised torque units
# ([-1, 1] = [-2, 2] N m, clipped) on 7^3 RBF features of the scaled (cos, sin, angular
# velocity), the main critic (Eq. 27) on a 60-transition window with gamma 0.9. The env's Box
# is bounded: no ranges needed. Chosen on the tuning seeds 101-103, 20,000 env steps
# (scripts/benchmark_gym.py --tune; docs/benchmarks.md): gamma 0.9 over 0.95 and 0.99, and
# over alpha 0.01, sigma_a 0.6, a tanh bound, reward scale 0.1 and a 200-transition window.
# No setting tried reaches the usual -200 bar: see docs/benchmarks.md for why.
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
