# genflow with the paper's sizes (GenFlowRL supplementary; REFERENCES.md).
seed: 0
envs:
  task: pick-n-place
  robot: ur5
  episodes: 50
  size: 480
  expert_noise_std: 0.004
  expert_noise_offset: 0.01
