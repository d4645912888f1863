# Agent parameters for the tunnel (paper section 3). One file serves every controller: the node
# declares only the parameters of the controller it runs and ignores the rest.
# Paper values: alpha 0.3, gamma 0.5, sigma 0.3, sigma_a 2.5, N 60, beta 0.999, theta_0 = 0, K 0.045.
kac_agent:
  ros__parameters:
    task: tunnel
    controller: kernel_ac_main
    profile:
      co_ref: 25.0             # CO_ref of Eq. 47 [ppm]
      k_weight: 0.045          # K of Eq. 47
      energy_unit_kwh: 16.0    # E_JF = energy / 16 kWh (fraction of full fan power per minute)
      co_low: 15.0             # state: peak CO scaled from [15, 35] ppm to [0, 1]
      co_high: 35.0
      use_source: true         # state: total traffic CO source (feed-forward)
      use_fans: false
    critic:                    # controllers 2 and 3 (kernel actor-critic)
      window: 60               # N
      gamma: 0.5
      beta: 0.999
      sigma: 0.3               # kernel width (normalised state units)
      epsilon: 0.001           # ridge of Eq. 27
    actor:
      alpha: 0.3               # learning rate of Eq. 43
      sigma_a: 2.5             # exploration std [fans]
      theta0: 0.0              # theta_initial = 0 (paper)
      offset: 15.0             # mean fans = 15 + theta^T phi(s): starts at the nominal count
      low: 0.0
      high: 32.0
    features:                  # k_theta(s) = offset + theta^T phi(s), Gaussian RBF grid
      per_dim: 5
      width: 0.25
    nac:                       # controller 1 (RLS natural actor-critic)
      gamma: 0.5
      alpha: 0.05
    dqn:
      gamma: 0.9
      reward_scale: 1.0
