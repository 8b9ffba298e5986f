# genflow quickstart: small sizes that run on a laptop CPU in minutes.
seed: 0
envs:
  task: pick-n-place
  robot: sphere
  episodes: 20
  size: 128
  expert_noise_std: 0.004
  expert_noise_offset: 0.01
