# tunnel_sim node parameters (defaults). Every parameter is declared with a descriptor
# (description, range, read_only) by the lockstep plant node: its own from
# kac_ros_common/lockstep.py (sim_seconds_per_step from tunnel_sim/node.py), the plant's from
# tunnel_sim.config.TunnelConfig (sources and calibration: docs/tunnel_plant.md).
# Floats must be written as floats (60.0, not 60): ROS parameters are statically typed.
tunnel_sim:
  ros__parameters:
    # --- node (real_time_factor, command_timeout, max_steps, republish_period: runtime too)
    seed: 0
    lockstep: true
    sim_seconds_per_step: 1.0
    real_time_factor: 1.0
    command_timeout: 10.0
    autostart: true          # false: idle until the first reset (orchestrated runs)
    max_steps: 0
    republish_period: 1.0
    publish_clock: true
    # rclpy executor: single_threaded (SingleThreadedExecutor; tells each message's publisher,
    # so only the plant's states and the agent's commands are taken) or events (rclpy's
    # EventsExecutor: about 25 % more lockstep steps per second, but it cannot deliver a
    # message's publisher, so that check is off)
    executor: "single_threaded"
    state_topic: "/tunnel/state"
    command_topic: "/tunnel/jet_fan_command"
    frame_id: "tunnel"
    # --- plant (read-only while running)
    tunnel_length_m: 3300.0
    cell_length_m: 50.0
    cross_section_m2: 70.0
    hydraulic_diameter_m: 8.5
    wall_friction: 0.02
    portal_loss_in: 0.5
    portal_loss_out: 1.0
    air_density: 1.15
    fans_installed: 32
    fans_nominal: 15
    fan_thrust_n: 1100.0
    fan_efficiency: 0.75
    fan_jet_velocity_m_s: 30.0
    fan_power_kw: 30.0
    fan_startup_surcharge: 0.3
    fan_startup_duration_s: 60.0
    fan_min_on_time_s: 300.0
    fan_min_off_time_s: 300.0
    fan_rotation_threshold_h: 4.0
    plant_seconds_per_step: 60.0
    cfl: 0.9
    max_substep_s: 10.0
    co_ambient_ppm: 1.0
    ef_car_g_km: 1.5
    ef_bus_g_km: 4.0
    ef_truck_g_km: 4.0
    emission_multiplier: 5.42
    ef_speed_exponent: 0.7
    ef_speed_ref_kmh: 60.0
    ef_speed_factor_max: 3.0
    cda_car_m2: 0.75
    cda_bus_m2: 4.5
    cda_truck_m2: 5.7
    speed_car_kmh: 80.0
    speed_bus_kmh: 75.0
    speed_truck_kmh: 70.0
    share_car: 0.75
    share_bus: 0.05
    share_truck: 0.2
    traffic_mode: "smooth"
    traffic_csv: ""
    traffic_mean_veh_h: 1000.0
    traffic_noise_sigma: 0.1
    traffic_noise_tau_s: 1800.0
    start_weekday: 0
    start_hour: 5.5
    congestion_rate_per_day: 0.5
    congestion_min_s: 600.0
    congestion_max_s: 1800.0
    congestion_speed_min_kmh: 10.0
    congestion_speed_max_kmh: 30.0
    congestion_flow_factor: 0.8
    nat_dp_mean_pa: 0.0
    nat_dp_std_pa: 20.0
    nat_dp_tau_s: 14400.0
