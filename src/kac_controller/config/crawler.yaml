# Agent parameters for the crawling robot (paper section 3, Fig. 1): Gibbs policy over the four
# joint actions, reward = forward body motion. gamma 0.95 and the 7 x 7 RBF actor features
# were chosen in exploratory runs, where gamma 0.9 mostly failed (docs/results_crawler.md).
kac_agent:
  ros__parameters:
    task: crawler
    controller: kernel_ac_main
    profile:
      reward_per_m: 100.0      # reward in cm of forward motion
    critic:
      window: 25               # N (Fig. 1 sweeps 5..60)
      gamma: 0.95
      beta: 0.999
      sigma: 0.3
      epsilon: 0.001
    actor:
      alpha: 0.005
      temperature: 1.0
      theta0: 0.0
    features:
      per_dim: 7
      width: 0.1667
    nac:
      gamma: 0.95
      alpha: 0.05
    dqn:
      gamma: 0.95
