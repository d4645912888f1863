# Tuned kernel actor-critic with the time of day (beyond the paper; docs/predictive.md):
# tunnel_tuned.yaml plus the plant clock's hour in the state (profile.use_time_of_day) and a
# critic horizon for the 5-8 minute fan-to-peak lag (gamma 0.875: 1/(1 - gamma) = 8 min),
# CO_ref 24.5. Evaluated in-process by scripts/experiment_predictive.py.
kac_agent:
  ros__parameters:
    task: tunnel
    controller: kernel_ac_main
    seed: 1
    profile:
      co_ref: 24.5             # the knob of docs/results.md section 2
      k_weight: 0.045          # Eq. 47, unchanged (the task)
      energy_unit_kwh: 16.0    # E_JF = fraction of full fan power: with 1 kWh the learner settles
                               # well above 25 ppm (docs/tuning.md, E_JF unit)
      co_low: 15.0             # kept: [20, 30] helped a little alone (-0.60 vs -0.72 reward)
      co_high: 35.0            # but was not better once the features were finer
      use_source: true         # kept: without the source std 1.37 vs 0.95 (feed-forward)
      use_fans: false          # kept off (period-2 flip-flops of the fan count)
      use_time_of_day: true    # (1 + sin)/2, (1 + cos)/2 of the hour
    critic:
      window: 60
      gamma: 0.875             # horizon 8 min (the fan-to-peak lag)
      beta: 0.999
      sigma: 0.3
      epsilon: 0.001
    actor:
      alpha: 1.0               # 0.3 -> 1.0: the biggest single gain (reward -0.72 -> -0.50);
                               # 0.1 was much worse, 1.5-2 unstable on some seeds with 7 RBFs/dim
      sigma_a: 2.5             # start of the annealing below (paper value)
      theta0: 0.0
      offset: 15.0
      low: 0.0
      high: 32.0
    features:
      per_dim: 7               # 5 -> 7 RBFs per dimension (width 0.25): std 0.95 -> 0.64;
      width: 0.25              # 9 (w 0.125) and 7 (w 1/6) were no better, 3 (w 0.5) worse
    decision_period:           # kac_controller/decision_period.py (wrappers; beyond the paper)
      period: 1                # holding the action k minutes helped at alpha 0.3 (k 2-3: starts
                               # 1.23 -> 0.56-0.77/min, reward -0.72 -> -0.59); with alpha 1 and
                               # the annealing below, k 2 (aggregate mean) cuts starts 0.78 ->
                               # 0.52/min but costs reward (-0.47 -> -0.53): off; set 2 + mean
                               # where fan wear matters ('sum' at k 3 diverged on 3 of 5 seeds)
      aggregate: sum
      sigma_start: 2.5         # anneal sigma_a linearly 2.5 -> 1.0 fans over the first 4000
      sigma_end: 1.0           # steps, actor alpha scaled by (sigma/2.5)^2 so that the
      sigma_steps: 4000        # Eq. 43 step alpha TD (a - mu)/sigma^2 keeps its size:
      alpha_power: 2.0         # starts 1.22 -> 0.78/min, std 0.57 -> 0.53
      explore_off_after: -1    # online to the end (the paper's protocol); greedy evaluation is
                               # reported separately in docs/tuning.md
    nac:                       # controller 1: unchanged (alpha 0.02, period 2 were worse on J)
      gamma: 0.5
      alpha: 0.05
    dqn:                       # DQN on Stable-Baselines3's footing (scripts/compare_sb3.py):
      gamma: 0.9               # SB3's tuned DQN setting carried over, chosen like it by CO std
      reward_scale: 1.0        # on seeds 101-103, smooth: 1.26 against 1.37 (tunnel.yaml),
      double: false            # 1.36 (eps_end 0.01, 3-step, lr 3e-4), 1.37 (this, double)
      learning_starts: 200     # steps before the first update
      eps_decay_steps: 1000    # SB3 exploration_fraction 0.2 of 5,000 steps; eps_end 0.05
      target_tau: 1.0          # hard target copy every 250 updates (SB3: every 250 steps)
      target_period: 250
      lr: 0.001
