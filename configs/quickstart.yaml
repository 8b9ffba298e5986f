# genflow quickstart: small sizes that run on a laptop CPU in minutes.
seed: 0
envs:
  task: pick-n-place
  robot: sphere
  episodes: 20
  size: 128
  expert_noise_std: 0.004
  expert_noise_offset: 0.01
collect:
  tasks: [pick-n-place]
  robots: []               # empty: every robot each task has
  episodes_per_task: 50   # rollouts per (task, robot); the paper: 1200 per task
  size: 128                # square images, pixels (the paper: 480)
  t: 32                    # flow frames
  grid_h: 32               # keypoint grid in the object's box
  grid_w: 32
  filters:
    moving_threshold_480: 50     # pixels at 480x480, scaled with the size
    segment_rule: object         # object (segmentation) | area (the paper's SAM rule)
    area_threshold_480: 10000    # pixels at 480x480, scaled with the area
    points: 128
  frames_every: 1          # store every k-th RGB frame (0: first frame only)
  store_tracks: true       # full-rate oracle tracks, ground truth for the tracker
  keep: success            # success | all
  workers: 2
  tracker: oracle
  shadows: true
  appearance: {colour: 0.0, light: 0.0, camera: 0.0}   # per-episode colour, light and camera (m) changes, e.g. 0.3, 0.3, 0.01 for tracker training data
flow:
  model:
    autoencoder:
      channels: 16           # first level; doubles per level up to 4x (8: held-out ADE 5.65 / FDE 11.13 px against 5.43 / 9.54, 4.5 min less; docs/results/flow-model.md)
      levels: 3              # 32x32 flow frame -> 4x4 latent
      latent_channels: 4
      kl_weight: 1.0e-6
      reconstruction: l1     # Stable Diffusion's L1 (l2: mean squared error)
      out_norm: false        # no GroupNorm before the last convolutions (Stable Diffusion's has one): held-out ADE 5.43 -> 4.98 px, the flow's end 9.59 -> 8.55 px (docs/results/flow-model.md)
    unet:
      channels: 32
      multipliers: [1, 2]    # 4x4 and 2x2 latent resolutions
      heads: 4
      motion_heads: 4
      lora_rank: 8           # the paper: 128
      lora_alpha: 8.0
    conditioning:
      dim: 64
      vocab: 512             # hash buckets of genflow's word tokenizer
      max_words: 12
      patch: 16              # first-frame patches, pixels
      keypoint_stride: 4     # every 4th grid row/column as keypoint tokens (1: all 1024)
      # genflow's addition, on here: a small conv head finds where the object ends in the
      # first frame (held-out 2.7 px at 128 px), and the UNet is conditioned on it. The
      # patch tokens alone never located the plate (docs/results/flow-model.md). false: the paper's.
      end_point: true
    ddim_steps: 25
    guidance: 1.0            # classifier-free guidance scale; 1: the conditional model alone (half the sampling work). With the head and anchor, held-out ADE 3.66 px at 1 against 4.34 at 3 (docs/results/flow-model.md); the paper: 8
    fill_static: true        # static points take the nearest moving point's motion in training (a smooth field for the autoencoder)
    # Two departures from the paper's diffusion (epsilon, uncentred): on this config's
    # 25 held-out episodes (8-channel autoencoder) they take the ADE from 9.83 to 5.65 px in the same time
    # (docs/results/flow-model.md). The paper's: prediction: epsilon, centre_latents: false.
    prediction: sample       # epsilon (the paper's) | sample (x_0) | v: what the UNet predicts
    centre_latents: true     # diffuse latents less the training mean latent (a zero prediction is the mean flow)
    samples: 1               # draws averaged per generated flow (the paper: 1)
    end_anchor: true         # each flow's end moved to the head's guess, in step with its own progress: the flow's end 7.5 -> 2.5 px, the quickstart's UR5 60% -> 90% (docs/results/rl-pick-n-place.md); false: the flow as sampled
  vae: {steps: 600, lr: 2.0e-3, batch: 32}
  decoder: {steps: 200, lr: 5.0e-4, batch: 32}
  spatial: {steps: 800, lr: 5.0e-4, batch: 16}
  motion: {steps: 600, lr: 3.0e-4, batch: 4}
  joint: {steps: 500, lr: 3.0e-4, batch: 4}
  weight_decay: 1.0e-2
  beta1: 0.9
  beta2: 0.999
  epsilon: 1.0e-8
  cond_drop: 0.1
  min_snr_gamma: null       # e.g. 5: min-SNR loss weighting (Hang et al. 2023); null: the plain MSE. It helped on 262 episodes and hurt on this config's 36 (docs/results/flow-model.md)
  ema_decay: null           # e.g. 0.99: sample from a moving average of the denoiser's weights (held-out ADE 8.68 -> 6.08 px on the pick-n-place data; docs/results/flow-model.md); null: the last weights
  holdout_every: 4           # every 4th episode is held out (25 of the quickstart's 100: enough to tell models apart)
  val_every: 50
  checkpoint_every: 100
rl:
  task: pick-n-place
  robot: ur5
  reward: genflow          # genflow | sparse | task-dense
  obs: flow                # flow | keypoints | pixels | state
  action_space: position   # position (xyz + gripper, rotation held) | full (the robot's whole action)
  frames: 160000           # environment steps of training (26,667 updates at update_every 2)
  action_repeat: 3         # Table 1
  episode_steps: 100       # the paper: episodes of at most 100 steps
  flow_horizon: 0          # env steps the generated flow spans (0: the mean expert episode of the flow model's dataset)
  flow_clock: episode      # episode: step s matches flow frame s (T-1) / flow_horizon (the paper's) | subgoal: waits at the flow's onset until the grasp
  lookahead: 2             # the policy sees the generated flow k agent steps ahead
  keypoints: 128
  flow_checkpoint: null    # a train-flow run (pipeline: the run it just trained)
  ddim_steps: 10           # DDIM steps of the reward's flows (0: the flow model's own)
  train_starts: 64         # distinct training starts, each with its flow made once (0: fresh every episode)
  train_start_base: 0      # reset seed of the first training start (another base: another draw of the same starts' distribution)
  tracker: oracle
  tracker_checkpoint: null
  image_size: 128          # frames for the flow model and the tracker
  camera: null             # the view of the flow, tracker and reward (null: the task's own, `overview` on the tabletop; `top`: straight down)
  pixels_size: 84
  # c: R_delta reaches 0 at 0.32 image widths (0.25: half a width; the sphere's held-out success 32% -> 50%, docs/results/rl-pick-n-place.md). success: the paper's 1.0 equals the best
  # shaped step (alpha + beta), so releasing the mug on the plate was barely worth it.
  # latch_subgoal: after the grasp, alpha + beta R_delta for the rest of the episode, also after a release (the paper's phases).
  # latch_after: environment steps of unbroken grasp before the latch engages (1: the first, the paper's reading).
  # subgoal_lift: metres the object must rise before the sub-goal counts (0: the grasp alone, the paper's reading).
  reward_params: {alpha: 0.25, beta: 0.75, tau: 10.0, c: 0.1, success: 2.0, reach_open: false, reach: 1.0, latch_subgoal: true, latch_after: 1, subgoal_lift: 0.0}
  noise: {gauss: 0.0, drift: 0.0, base_px_480: 5.0}
  discount: 0.99
  nstep: 3
  batch: 256
  lr: 3.0e-4               # Table 1: 1e-4 (for networks 4x wider)
  critic_tau: 0.01
  seed_frames: 4000
  exploration_steps: 2000
  std_from: 1.0
  std_to: 0.1
  std_steps: 20000
  std_clip: 0.3
  update_every: 2          # Table 1 (1: within the seeds' spread per frame, 1.45x fewer frames/s: docs/results/rl-pick-n-place.md)
  replay_capacity: 1000000
  feature_dim: 50
  hidden_dim: 256
  shift_pad: 4
  eval_every: 10000
  eval_episodes: 10
  checkpoint_every: 10000
  select: best             # eval uses the policy of the best training evaluation (its own starts), not the last
  action_scale: 1.0        # the policy's translation times this (below 1: less per decision; 1: the robot's own scale)
  height_target: null      # [low, high] m: the policy's third number names a tool height (genflow's departure; null: the paper's displacement)
  demo_resets: 0.0         # share of training episodes started partway through the scripted expert's rollout (0: the paper's resets)
  demo_curriculum: uniform # uniform | frontier: demo-reset shares drawn mostly where the policy succeeds about half the time
  # A departure from the paper, on by default here: the UR5 learns nothing in
  # the quickstart's frames without it (0-2% held-out against 60% with it;
  # docs/results/rl-pick-n-place.md). 0 is the paper's learner.
  demo_episodes: 50        # scripted-expert episodes kept in the replay all run
  demo_batch: 0.25         # share of each batch drawn from them (0.5, RLPD's symmetric sampling: 57%)
  tool_offset: false       # obs flow: also the tool's offset from the first frame's 3-D keypoint centroid (decimetres)
  require_release: false   # true: complete only once the gripper has let go too (pick-n-place; the task's own test, TASKS.md's and Im2Flow2Act's, looks at the mug only)
  end_on_failure: false    # true: an episode ends when its task has failed (pick-n-place: the mug knocked over), a terminal state; genflow's addition, the paper runs every episode to its time limit
  obs_norm: seed-frames    # none | seed-frames: each observation dimension centred and scaled by its seed-frame mean and deviation, then frozen
  overlap: true            # each update beside the env step it follows, evaluations on two envs (two cores; the same results as false)
  spread_update: true      # each update runs beside both steps up to the next; the second acts with the actor from before it (docs/design/rl.md)
tracker:
  model:
    channels: 48           # stride-4 feature width
    levels: 3              # pyramid strides 4, 8, 16
    radius: 3              # 7 x 7 correlation window per level
    dim: 64                # transformer token width
    heads: 4
    blocks: 2              # each: attention along time, then across tracks
    virtual_tracks: 16
    iterations: 4          # refinements per window
    window: 8              # frames per sliding window
    stride: 4              # frames between windows (online lag up to stride - 1)
  steps: 1800             # about an hour on 2 cores
  lr: 5.0e-4               # peak; 50 warm-up steps, then a cosine to a tenth
  weight_decay: 1.0e-4
  batch: 4                 # clips per step
  points: 64               # tracks per clip
  object_share: 0.75       # tracks from the moving object's points; the rest from the keypoint grid
  max_frame_step: 3        # clips take every k-th frame, k in 1..=3
  gamma: 0.8
  occluded_weight: 0.2
  visibility_weight: 1.0
  augment: {brightness: 0.15, contrast: 0.2, colour: 0.15, noise: 0.01}
  holdout_every: 10
  val_every: 100
  checkpoint_every: 100
pipeline:
  flow_stage: joint        # vae then one joint stage: the best held-out flow errors in the time budget
  eval_episodes: 20
