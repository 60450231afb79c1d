"""ROS 2 adapters of icl_bringup: nodes that turn messages into calls of the core."""
