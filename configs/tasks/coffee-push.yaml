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
