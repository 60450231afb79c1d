"""Multimodal DQN, incremental curriculum trainer, policy node and ROS-aware trainer."""
