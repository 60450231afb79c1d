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
    # the training run (TrainConfig)
    instruction: find the bread, take it, go to the fridge, and place the bread inside
    objects: [bowl, bread, vase]
    curriculum: true
    layout: kitchen
    layouts: ""                  # "" = just layout; e.g. gen:0-63 (training seeds only)
    instructions: ""             # "" = instruction; templates | paper | FILE
    heldout_pairs: ""            # object:receptacle,...; "" with templates = the default held-out pairs
    image_size: 128
    holdout_fraction: 0.2
    seed: 1
    encoder: sim
    encoder_weights: ""
    pretrain_frames: 1500
    pretrain_epochs: 12
    pretrain_objective: labels   # labels | contrastive (label-free)
    max_tokens: 16
    lstm_hidden: 64
    hidden_sizes: [640, 512, 256]
    history_frames: 1            # frames the MDQN reads, newest first (1: the paper's single frame)
    optimizer: adam
    learning_rate: 0.0005
    learning_rate_drop: 0.25
    learning_rate_drop_at: 0.85
    gamma: 0.97
    n_step: 3
    batch_size: 512
    replay_capacity: 100000
    learning_starts: 1000
    updates_per_step: 0.0625
    target_sync_updates: 100     # hard syncs: with target_tau 0, and once the target acts (target_after_drop)
    target_tau: 0.0
    grad_clip: 10.0
    advantage_alpha: 0.9         # advantage learning: alpha x the action gap off the TD target (0: Double DQN)
    rehearsal_fraction: 0.0      # > 0: that share of each minibatch keeps earlier stages' Q-values
    rehearsal_capacity: 20000
    bf16_updates: true
    epsilon_start: 0.9
    epsilon_restart: 0.5
    epsilon_end: 0.0
    epsilon_decay_fraction: 0.1
    guide_fraction: 0.5          # the previous stage rolls in that share of a later stage's episodes
    failed_start_fraction: 0.25  # that share of training episodes starts where the latest check failed
    failed_start_epsilon: 0.1    # ... and explores at this epsilon at least
    guide_loop_guard: false      # the guide acts through a loop guard (tries another action on a view it saw)
    maxtime: 200
    n_envs: 8
    stage_episodes: 3000
    min_stage_episodes: 300
    success_threshold: 0.95
    success_window: 100
    greedy_check_every: 100
    greedy_check_replay: true
    check_loop_guard: false      # the greedy checks act through a loop guard (as the policy node's loop_guard)
    stage_retries: 2
    check_early_stop: false
    check_cycle_stop: true       # a check episode whose situation comes back fails there (it would loop)
    check_confirm_episodes: 300  # a passing check plays this many more; all together must pass
    policy_network: target_after_drop  # online, then (a check reached learning_rate_drop_at) the target snapshot
    reward:
      step_penalty: -0.05
      stage_rewards: [5.0, 10.0, 15.0, 20.0]
      scaling: incremental
      shaping: positive
    exp_name: icl
    runs_dir: runs
    checkpoint_every: 500
    final_eval_episodes: 100
    torch_threads: 0              # 0: OMP_NUM_THREADS where set, else one per CPU
    device: auto
