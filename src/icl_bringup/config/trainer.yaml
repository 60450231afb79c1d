# Parameters of the icl_trainer node (`ros2 launch icl_bringup icl.launch.py train:=true`): the
# node's own (icl_policy_node.ros.trainer_node.TrainerNodeConfig, the ROS backend's topics and
# timeouts included) and every field of the training run (icl_policy_node.core.train_config.TrainConfig),
# with their defaults (checked by tests/test_launch.py). `/**` applies them under any name and namespace.
# Use: ros2 run icl_policy_node trainer --ros-args --params-file <share/icl_bringup>/config/trainer.yaml
/**:
  ros__parameters:
    # the node (TrainerNodeConfig)
    backend: inprocess           # inprocess: local worlds; ros: a running sim node (start it with stages_topic:=training/task)
    instruction_from_topic: false
    stages_topic: instruction/stages
    progress_topic: training/progress
    run_dir: ""                  # "" = <runs_dir>/ICLKitchen-v0__<exp_name>__<seed>__<time>
    task_topic: training/task
    image_topic: camera/image_raw
    state_topic: sim/state
    cmd_vel_topic: cmd_vel
    gripper_service: gripper
    reset_service: sim/reset
    answer_timeout: 10.0
    retry_period: 2.0
    camera_qos: auto             # auto | sensor_data | reliable | latched
    # the training run (TrainConfig), one group per concern: the parameter is <group>.<field>
    seed: 1
    task:
      instruction: find the bread, take it, go to the fridge, and place the bread inside
      objects: [bowl, bread, vase]
      instructions: ''
      heldout_pairs: ''
      layout: kitchen
      layouts: ''
      image_size: 128
      holdout_fraction: 0.2
      maxtime: 200
    encoder:
      name: sim
      weights: ''
      pretrain_frames: 1500
      pretrain_epochs: 12
      pretrain_objective: labels
    model:
      max_tokens: 16
      lstm_hidden: 64
      hidden_sizes: [640, 512, 256]
      history_frames: 1
    dqn:
      gamma: 0.97
      n_step: 3
      replay_capacity: 100000
      target_sync_updates: 100
      target_tau: 0.0
      advantage_alpha: 0.9
      policy_network: target_after_check
    optimisation:
      optimizer: adam
      learning_rate: 0.0005
      learning_rate_drop: 0.25
      batch_size: 512
      learning_starts: 1000
      updates_per_step: 0.0625
      grad_clip: 10.0
      bf16_updates: true
    exploration:
      epsilon_start: 0.9
      epsilon_restart: 0.5
      epsilon_end: 0.0
      epsilon_decay_fraction: 0.1
      guide_fraction: 0.5
      guide_loop_guard: false
      failed_start_fraction: 0.25
      failed_start_epsilon: 0.1
    curriculum:
      enabled: true
      stage_episodes: 3000
      min_stage_episodes: 300
      stage_retries: 2
    checks:
      success_threshold: 0.95
      success_window: 100
      every: 100
      confirm_episodes: 300
      loop_guard: false
      cycle_stop: true
      learning_rate_drop_at: 0.85
      target_acts_at: 0.85
    reward:
      step_penalty: -0.05
      stage_rewards: [5.0, 10.0, 15.0, 20.0]
      scaling: incremental
      shaping: positive
    run:
      exp_name: icl
      runs_dir: runs
      checkpoint_every: 500
      final_eval_episodes: 100
      n_envs: 8
      torch_threads: 0
      device: auto
