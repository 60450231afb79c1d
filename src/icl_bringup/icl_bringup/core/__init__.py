"""Rclpy-free core of icl_bringup."""
