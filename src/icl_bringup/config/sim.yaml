# Parameters of the icl_sim node: icl_sim_node.core.sim_config.SimNodeConfig, with its defaults
# (tests/test_launch.py checks that they are exactly those). `/**` applies them to the node
# whatever its name and namespace, so `ros2 launch icl_bringup icl.launch.py namespace:=/r1` uses
# them too. Topic and service names are relative: they resolve inside the node's namespace.
# Use: ros2 run icl_sim_node sim_node --ros-args --params-file <share/icl_bringup>/config/sim.yaml
/**:
  ros__parameters:
    layout: kitchen
    image_size: 128
    seed: 0
    task_stage: -1
    start_set: heldout
    reward:            # for plans that bring no reward config (the ROS trainer's bring their own)
      step_penalty: -0.05
      stage_rewards: [5.0, 10.0, 15.0, 20.0]
      scaling: incremental
      shaping: neutral
    motion_mode: discrete
    control_rate_hz: 20.0
    command_timeout_s: 0.5
    max_linear_speed: 1.0
    max_angular_speed: 6.283185307179586
    camera_topic: camera/image_raw
    odom_topic: odom
    state_topic: sim/state
    cmd_vel_topic: cmd_vel
    stages_topic: instruction/stages
    gripper_service: gripper
    reset_service: sim/reset
    service_queue_depth: 1000
