"""Running the system: orchestrated ROS runs, in-process episodes, Ray sweeps, the trial cache, progress."""
