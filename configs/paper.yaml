# genflow with the paper's sizes (the GenFlowRL supplementary material).
seed: 0
envs:
  task: pick-n-place
  robot: ur5
  episodes: 50
  size: 480
  expert_noise_std: 0.004
  expert_noise_offset: 0.01
collect:
  tasks: [pick-n-place]
  robots: []               # empty: every robot each task has
  episodes_per_task: 1200   # rollouts per (task, robot); the paper: 1200 per task
  size: 480                # square images, pixels (the paper: 480)
  t: 32                    # flow frames
  grid_h: 32               # keypoint grid in the object's box
  grid_w: 32
  filters:
    moving_threshold_480: 50     # pixels at 480x480, scaled with the size
    segment_rule: object         # object (segmentation) | area (the paper's SAM rule)
    area_threshold_480: 10000    # pixels at 480x480, scaled with the area
    points: 128
  frames_every: 0          # store every k-th RGB frame (0: first frame only)
  store_tracks: false      # full-rate oracle tracks, ground truth for the tracker
  keep: success            # success | all
  workers: 2
  tracker: oracle
  shadows: true
flow:
  model:
    autoencoder:
      channels: 16           # first level; doubles per level up to 4x
      levels: 3              # 32x32 flow frame -> 4x4 latent
      latent_channels: 4
      kl_weight: 1.0e-6
      reconstruction: l1     # Stable Diffusion's L1 (l2: mean squared error)
    unet:
      channels: 128
      multipliers: [1, 2]    # 4x4 and 2x2 latent resolutions
      heads: 8
      motion_heads: 8
      lora_rank: 128         # the paper: 128
      lora_alpha: 128.0
    conditioning:
      dim: 256
      vocab: 512             # hash buckets of genflow's word tokenizer
      max_words: 12
      patch: 32              # first-frame patches, pixels (480 / 32 = 15 x 15)
      keypoint_stride: 1     # every grid point is a keypoint token
      end_point: false       # no end-point head: the first frame reaches the UNet as patch tokens only
    ddim_steps: 25
    guidance: 8.0
    prediction: epsilon      # the UNet predicts the noise (Stable Diffusion 1.x)
    centre_latents: false
    samples: 1               # one draw per generated flow
    end_anchor: false
  vae: {steps: 20000, lr: 1.0e-4, batch: 64}
  decoder: {steps: 20000, lr: 5.0e-5, batch: 64}   # the paper: 400 epochs at 5e-5
  spatial: {steps: 20000, lr: 1.0e-4, batch: 32}
  motion: {steps: 20000, lr: 1.0e-4, batch: 8}     # the paper: 300 epochs at 1e-4
  joint: {steps: 20000, lr: 1.0e-4, batch: 8}
  weight_decay: 1.0e-2
  beta1: 0.9
  beta2: 0.999
  epsilon: 1.0e-8
  cond_drop: 0.1
  min_snr_gamma: null        # the paper's plain MSE
  ema_decay: null            # the last weights (no moving average)
  holdout_every: 10          # every 10th episode is held out
  val_every: 500
  checkpoint_every: 1000
rl:
  task: pick-n-place
  robot: ur5
  reward: genflow
  obs: flow
  action_space: full       # 6-D end-effector displacement + gripper
  frames: 1000000
  action_repeat: 3         # Table 1
  episode_steps: 100
  flow_horizon: 0          # 0: the mean expert episode length of the flow model's dataset
  lookahead: 2
  keypoints: 128
  flow_checkpoint: null
  ddim_steps: 0
  train_starts: 0          # a fresh start and flow every episode
  tracker: oracle
  tracker_checkpoint: null
  image_size: 480
  pixels_size: 84
  reward_params: {alpha: 0.25, beta: 0.75, tau: 10.0, c: 0.25, success: 1.0, reach: 1.0, latch_subgoal: true, latch_after: 1, subgoal_lift: 0.0}   # reach: the reaching term's weight (1: the paper's)
  noise: {gauss: 0.0, drift: 0.0, base_px_480: 5.0}
  discount: 0.99           # Table 1 from here on
  nstep: 3
  batch: 256
  lr: 1.0e-4
  critic_tau: 0.01
  seed_frames: 4000
  exploration_steps: 2000
  std_from: 1.0
  std_to: 0.1
  std_steps: 3000000
  std_clip: 0.3
  update_every: 2
  replay_capacity: 1000000
  feature_dim: 50
  hidden_dim: 1024
  shift_pad: 4
  eval_every: 20000
  eval_episodes: 20
  checkpoint_every: 20000
  select: best             # eval uses the policy of the best training evaluation (its own starts), not the last
  action_scale: 1.0        # the policy's translation times this (below 1: less per decision; 1: the robot's own scale)
  height_target: null      # [low, high] m: the policy's third number names a tool height (genflow's departure; null: the paper's displacement)
  demo_resets: 0.0         # share of training episodes started partway through the scripted expert's rollout (0: the paper's resets)
  demo_curriculum: uniform # uniform | frontier: demo-reset shares drawn mostly where the policy succeeds about half the time
  demo_episodes: 0         # scripted-expert episodes kept in the replay all run (genflow's departure; 0: the paper's, none)
  demo_batch: 0.5          # share of each batch drawn from them (RLPD's symmetric sampling)
  tool_offset: false       # obs flow: also the tool's offset from the first frame's 3-D keypoint centroid (decimetres)
  require_release: false   # true: complete only once the gripper has let go too (pick-n-place; the task's own test, TASKS.md's and Im2Flow2Act's, looks at the mug only)
  end_on_failure: false    # true: an episode ends when its task has failed (pick-n-place: the mug knocked over), a terminal state; genflow's addition, the paper runs every episode to its time limit
  obs_norm: seed-frames    # none | seed-frames: each observation dimension centred and scaled by its seed-frame mean and deviation, then frozen
  overlap: true            # each update beside the env step it follows, evaluations on two envs (two cores; the same results as false)
  spread_update: false     # true: with update_every > 1, each update runs beside all the steps up to the next (lagged actions)
tracker:
  model:
    channels: 128          # CoTracker: 128-D stride-4 features, 4 levels, radius 3
    levels: 4
    radius: 3
    dim: 384
    heads: 8
    blocks: 6
    virtual_tracks: 64
    iterations: 4
    window: 8              # CoTracker's online windows: 8 frames, stride 4
    stride: 4
  steps: 50000
  lr: 5.0e-4
  weight_decay: 1.0e-5
  batch: 1
  points: 256
  object_share: 0.75
  max_frame_step: 3
  gamma: 0.8
  occluded_weight: 0.2
  visibility_weight: 1.0
  augment: {brightness: 0.15, contrast: 0.2, colour: 0.15, noise: 0.01}
  holdout_every: 10
  val_every: 500
  checkpoint_every: 500
pipeline:
  flow_stage: all          # the paper's stages: vae, decoder, spatial, motion
  eval_episodes: 20
