"""ROS 2 adapters of icl_common: nodes that turn messages into calls of the core."""
