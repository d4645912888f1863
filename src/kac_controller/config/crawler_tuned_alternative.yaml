# Tuned agent parameters for the crawling robot, alternative critic (Eq. 29); beyond the paper.
# Same format as crawler.yaml (the paper setting, kept unchanged). Chosen on tuning seeds
# 101-106 (20,000 steps, last 1,000 scored, N in 15 25 40 60); skip_repeats added after seeds
# 1-20; reported on held-out seeds 21-40: docs/results_crawler.md ("The final configuration on
# held-out seeds 21-40"). Changes vs crawler.yaml:
#   critic.td_error     in_window -> pre_update: the TD error of Eq. 44 from the critic fitted
#                       before it saw the transition. With the in-window TD error Eq. 29 fits
#                       H V = R on the window almost exactly, so the TD error is ~0 and carries
#                       no information about the action (diagnosis)
#   critic.inverse_reg  1e-3 -> 0.1: c of (K + cI)^-1 as a kernel-ridge regulariser; at 1e-3 the
#                       window's near-duplicate lattice states make V swing between them
#                       (1.0 over-smooths: N = 15 failed on the tuning seeds)
#   critic.sigma        0.3 -> 0.5 (0.7 failed at N = 15 with c = 0.1 on the tuning seeds)
#   actor.alpha         0.005 -> 0.02 (0.05 left more trials on a slower gait)
#   critic.skip_repeats false -> true: a transition that repeats the last admitted one (a joint-limit
#                       self-loop) is not admitted, so the window keeps the rewarded transitions longer
#                       (the reward-free-window failure of seeds 1-20)
kac_agent:
  ros__parameters:
    task: crawler
    controller: kernel_ac_alternative
    seed: 1
    profile:
      reward_per_m: 100.0      # reward in cm of forward motion (unchanged)
    critic:
      window: 25               # N (Fig. 1 sweeps it)
      gamma: 0.95
      beta: 0.999
      sigma: 0.5
      inverse_reg: 0.1
      td_error: pre_update
      skip_repeats: true
    actor:
      alpha: 0.02
      temperature: 1.0
      theta0: 0.0
    features:
      per_dim: 7
      width: 0.1667
