"""Rclpy-free core of icl_policy_node."""
