# Residual kernel actor-critic with the time of day (beyond the paper; docs/predictive.md):
# tunnel_residual.yaml plus the plant clock's hour in the state (profile.use_time_of_day) and
# a critic horizon for the 5-8 minute fan-to-peak lag (gamma 0.875: 1/(1 - gamma) = 8 min),
# base setpoint 24.5. Evaluated in-process by scripts/experiment_predictive.py.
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
      use_time_of_day: true    # (1 + sin)/2, (1 + cos)/2 of the hour
    critic:                    # the paper's critic settings
      window: 60
      gamma: 0.875             # horizon 8 min (the paper: 0.5)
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
      setpoint: 24.5
      kp: 4.5
      ki: 0.35
      k_ff: 30.0
      source_ref: 2.635
      n_bias: 15.0
      q_hyst: 0.3
