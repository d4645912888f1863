"""MCAP bags: writing and reading them (rosbag2 layout), the recorder process, playback."""
