# Parameters of the icl_policy node: icl_policy_node.core.policy_config.PolicyNodeConfig, with its
# defaults (checked by tests/test_launch.py). `/**` applies them under any node name and namespace.
# Use: ros2 run icl_policy_node policy_node --ros-args --params-file <share/icl_bringup>/config/policy.yaml
/**:
  ros__parameters:
    checkpoint: ""     # "" = the model shipped with icl_policy_node (models/icl_paper_kitchen.pt)
    stage: -1          # -1 = the full plan, k = its first k+1 subtasks
    max_steps: 200
    image_topic: camera/image_raw
    stages_topic: instruction/stages
    state_topic: sim/state
    cmd_vel_topic: cmd_vel
    status_topic: policy/status
    gripper_service: gripper
    reload_period: 1.0
    answer_timeout: 5.0
    torch_threads: 1
    device: auto       # auto | cpu | cuda | cuda:N
    mode: sim          # sim: paired with /sim/state, stops at success/failure; camera: frames alone (a real robot)
    min_action_period: 1.0
    loop_guard: false  # true: no repeated action on a view seen before while an untried one is left
    camera_qos: auto   # auto | sensor_data | reliable | latched
