"""Rclpy-free core of icl_instruction_node."""
