"""ROS 2 adapters of icl_instruction_node: nodes that turn messages into calls of the core."""
