# Agent parameters for Acrobot-v1 on the gym task: a Gibbs actor over the three torques on 3^6
# RBF features of the scaled state, the main critic (Eq. 27) on a 200-transition window. The
# two angular velocities are bounded in the env's Box (4 pi, 9 pi rad/s) but stay far inside:
# their ranges here are [-6, 6] and [-12, 12] (values outside are clipped). Chosen on the
# tuning seeds 101-103, 20,000 env steps (scripts/benchmark_gym.py --tune; docs/benchmarks.md):
# window 200 over 60, actor alpha 0.01 over 0.03, 3 RBF centres per dimension over 4.
kac_agent:
  ros__parameters:
    task: gym
    controller: kernel_ac_main
    profile:
      env_id: Acrobot-v1
      obs_low: [-1.0, -1.0, -1.0, -1.0, -6.0, -12.0]
      obs_high: [1.0, 1.0, 1.0, 1.0, 6.0, 12.0]
    critic:
      window: 200
      gamma: 0.99
      sigma: 0.3
    actor:
      alpha: 0.01
      temperature: 1.0
    features:
      per_dim: 3
      width: 0.35
