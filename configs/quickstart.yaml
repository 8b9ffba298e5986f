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
  episodes_per_task: 20   # rollouts per (task, robot); the paper: 1200 per task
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
