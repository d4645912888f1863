# Agent parameters for CartPole-v1 on the gym task: a Gibbs actor over the two pushes on 5^4
# RBF features of the scaled state, the main critic (Eq. 27) on a 60-transition window. The
# cart and pole velocities are unbounded in the env's Box, so their ranges are declared here
# (values outside are clipped onto the edge of [0, 1]). Chosen on the tuning seeds 101-103,
# 20,000 env steps (scripts/benchmark_gym.py --tune; docs/benchmarks.md): actor alpha 0.003
# over 0.01, 0.03 and a 200-transition window.
kac_agent:
  ros__parameters:
    task: gym
    controller: kernel_ac_main
    profile:
      env_id: CartPole-v1
      obs_low: [-2.4, -2.0, -0.2095, -3.0]
      obs_high: [2.4, 2.0, 0.2095, 3.0]
    critic:
      window: 60
      gamma: 0.99
      sigma: 0.3
    actor:
      alpha: 0.003
      temperature: 1.0
    features:
      per_dim: 5
      width: 0.25
