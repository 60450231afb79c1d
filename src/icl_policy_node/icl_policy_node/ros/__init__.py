"""ROS 2 adapters of icl_policy_node: nodes that turn messages into calls of the core."""
