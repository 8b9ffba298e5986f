# coffee-push on the Sawyer (Meta-World): the quickstart's sizes (2 CPU cores), with
# a flow model trained on this task's Sawyer data.
base: quickstart
set:
  collect.tasks: [coffee-push]
  collect.robots: [sawyer]
  envs.task: coffee-push
  envs.robot: sawyer
  rl.task: coffee-push
  rl.robot: sawyer
  # The mug moves 8-18 cm, mostly away from the corner camera, and the
  # episode ends once it is within 7 cm of the goal: at the quickstart's
  # 50 px (13 px at 128 px) most episodes had no point that passed the
  # moving filter (17 of 20 dropped, docs/results/metaworld.md); at 12 px
  # (3.2 px at 128 px) 6 of 6 were kept in a trial collect.
  collect.filters.moving_threshold_480: 12
  rl.demo_episodes: 0   # the paper's learner (the quickstart keeps expert episodes in its replay, a departure)
  flow.model.conditioning.end_point: false   # the flow model as the table's cells were measured (the quickstart adds an end-point head)
  flow.model.end_anchor: false
  flow.model.guidance: 3.0                   # the table's cells were sampled at 3 (the quickstart now samples at 1)
