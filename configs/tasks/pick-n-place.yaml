# pick-n-place on the UR5: the quickstart's sizes (2 CPU cores), with a flow model
# trained on this task's data from every robot that has it.
base: quickstart
set:
  collect.tasks: [pick-n-place]
  collect.robots: []
  envs.task: pick-n-place
  envs.robot: ur5
  rl.task: pick-n-place
  rl.robot: ur5
  rl.demo_episodes: 0   # the paper's learner (the quickstart keeps expert episodes in its replay, a departure)
  flow.model.conditioning.end_point: false   # the flow model as the table's cells were measured (the quickstart adds an end-point head)
  flow.model.end_anchor: false
  flow.model.guidance: 3.0                   # the table's cells were sampled at 3 (the quickstart now samples at 1)
