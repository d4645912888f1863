"""What the kac nodes (tunnel_sim, crawler_sim, kac_controller) share: the parameter schema
(schema, parameters), the plants' topic table (topics), the lockstep plant node (lockstep,
plant_state) and the runtime helpers (runtime)."""
