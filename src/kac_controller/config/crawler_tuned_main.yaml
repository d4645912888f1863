# Tuned agent parameters for the crawling robot, main critic (Eq. 27); beyond the paper.
# Same format as crawler.yaml (the paper setting, kept unchanged). Chosen on tuning seeds
# 101-106 (20,000 steps, last 1,000 scored, N in 15 25 40 60); skip_repeats added after seeds
# 1-20; reported on held-out seeds 21-40: docs/results_crawler.md ("The final configuration on
# held-out seeds 21-40"). Changes vs crawler.yaml:
#   critic.td_error  in_window -> pre_update: the TD error of Eq. 44 from the critic fitted
#                    before it saw the transition; the paper's in-window TD error is the fit's
#                    own residual and says little about the action (diagnosis)
#   critic.sigma     0.3 -> 0.7: the window's few distinct lattice states reach the whole lattice
#   actor.alpha      0.005 -> 0.05
#   critic.skip_repeats  false -> true: a transition that repeats the last admitted one (a
#                    joint-limit self-loop) is not admitted, so the window keeps the rewarded
#                    transitions longer (the reward-free-window failure of seeds 1-20)
kac_agent:
  ros__parameters:
    task: crawler
    controller: kernel_ac_main
    seed: 1
    profile:
      reward_per_m: 100.0      # reward in cm of forward motion (unchanged)
    critic:
      window: 25               # N (Fig. 1 sweeps it)
      gamma: 0.95
      beta: 0.999
      sigma: 0.7
      epsilon: 0.001
      td_error: pre_update
      skip_repeats: true
    actor:
      alpha: 0.05
      temperature: 1.0
      theta0: 0.0
    features:
      per_dim: 7
      width: 0.1667
