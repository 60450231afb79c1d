"""Rclpy-free core of icl_sim_node."""
