"""Gymnasium: the tasks as Gymnasium environments (in-process and over ROS 2) and the benchmark against SB3."""
