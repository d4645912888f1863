"""Road-tunnel ventilation plant (pure numpy core) and its ROS node (tunnel_sim.node)."""
from .allocator import JetFanAllocator
from .config import TunnelConfig
from .plant import TunnelPlant, TunnelStepResult, result_signals
from .traffic import VEHICLE_CLASSES, TrafficCSVError, TrafficSource, load_counts_csv

__all__ = ["JetFanAllocator", "TunnelConfig", "TunnelPlant", "TunnelStepResult", "result_signals",
           "VEHICLE_CLASSES", "TrafficCSVError", "TrafficSource", "load_counts_csv"]
