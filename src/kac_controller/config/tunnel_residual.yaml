# Residual kernel actor-critic for the tunnel (beyond the paper; kac_controller/residual.py):
# n = shield(round(PI(s) + a)), a ~ N(theta^T phi(s), sigma_a^2), theta learned online by the
# paper's sliding-window kernel critic (Eq. 27) and Eq. 43 from the first minute.
# Chosen on tuning seeds 101-105 (smooth and realistic traffic); reported on seeds 1-10:
# docs/tuning.md ("Residual kernel actor-critic"), scripts/experiment_pareto.py.
kac_agent:
  ros__parameters:
    task: tunnel
    controller: kernel_ac_residual
    seed: 1
    profile:
      co_ref: 25.0             # Eq. 47, unchanged (the task)
      k_weight: 0.045
      energy_unit_kwh: 16.0
      co_low: 15.0
      co_high: 35.0
      use_source: true
      use_fans: false
    critic:                    # the paper's critic settings
      window: 60
      gamma: 0.5
      beta: 0.999
      sigma: 0.3
      epsilon: 0.001
    actor:
      alpha: 0.3               # Eq. 43 learning rate
      sigma_a: 1.0             # exploration of the residual [fans]
      theta0: 0.0              # theta = 0: the controller starts as the PI
    features:
      per_dim: 5
      width: 0.25
    residual:
      residual_max_fans: 4.0   # |a| <= 4 fans
      safety: true
      co_hard_ppm: 25.5        # above: never fewer fans than the PI
      boost_fans: 0
      explore_co_max_ppm: 25.0 # no exploration noise above 25 ppm
      lagrange_target: -1.0    # off
      use_trend: false
    base:                      # the tuned PI (baselines.PIController defaults)
      setpoint: 24.75
      kp: 4.5
      ki: 0.35
      k_ff: 30.0
      source_ref: 2.635
      n_bias: 15.0
      q_hyst: 0.3
