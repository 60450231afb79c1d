# Parameters of the icl_instruction node: icl_instruction_node.ros.instruction_node.InstructionNodeConfig,
# with its defaults (checked by tests/test_launch.py). `/**` applies them under any name and namespace.
# Use: ros2 run icl_instruction_node instruction_node --ros-args --params-file <share/icl_bringup>/config/instruction.yaml
/**:
  ros__parameters:
    instruction_topic: instruction
    stages_topic: instruction/stages
    error_topic: instruction/error
