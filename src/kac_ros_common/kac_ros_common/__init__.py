"""ROS 2 runtime helpers shared by the kac nodes (tunnel_sim, crawler_sim, kac_controller)."""
