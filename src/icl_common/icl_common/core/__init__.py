"""Rclpy-free core of icl_common."""
