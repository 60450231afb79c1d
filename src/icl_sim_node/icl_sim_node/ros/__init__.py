"""ROS 2 adapters of icl_sim_node: nodes that turn messages into calls of the core."""
