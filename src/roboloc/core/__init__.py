"""The estimation core: pure numpy (plus compiled kernels). No I/O, no ROS, nothing at import."""
