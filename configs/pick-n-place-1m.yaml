# The paper's learner on UR5 pick-n-place to 1,000,000 frames, the runs of
# docs/results/rl-pick-n-place.md: no expert episodes in the replay, the
# paper's resets, an evaluation and a checkpoint every 25,000 frames;
# everything else the quickstart's. About an hour per run on 2 CPU cores.
#   genflow train-rl --config configs/pick-n-place-1m.yaml --flow-checkpoint FLOW --seed S --out RUN
# One departure from the paper, on here: the sub-goal counts once the mug is
# 2 cm off the table (`subgoal_lift`), because the 2-D flow pays a mug slid
# along the table as a lifted one. Held-out over 60 episodes, seeds 0-3, with
# it: 30 / 87 / 55 / 70%; with the paper's sub-goal (`--set
# rl.reward_params.subgoal_lift=0`): 85 (an earlier build's flow model) / 88 / 2 / 87%;
# sparse: 0 / 15 / 15 / 0%. With it every seed is at least 30 points ahead of sparse.
base: quickstart
set:
  rl.frames: 1000000
  rl.demo_episodes: 0
  rl.eval_every: 25000
  rl.checkpoint_every: 25000
  rl.reward_params.subgoal_lift: 0.02
