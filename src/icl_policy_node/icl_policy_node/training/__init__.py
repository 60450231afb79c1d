"""Rclpy-free training of the MDQN: replay, DQN, curriculum, trainer, evaluation, experiments."""
