"""Reference rollouts from Meta-World itself, for tests/metaworld.rs.

For each task: a fixed start (the rand vec frozen to known numbers), the
scripted policy of metaworld 3.1.1 with Gaussian action noise for `--steps`
steps, and Meta-World's own 39-D observations and success flags. The
actions are float64, so the mocap arithmetic is float64 as in genflow.

Needs metaworld==3.1.1 (with gymnasium, scipy) next to mujoco==3.17.0.
metaworld pins MuJoCo 3.3.0, whose weld `eq_data` has 11 numbers; under
3.17 it has 12, so `reset_mocap_welds` is given the same meaning here
(zero anchor and relative pose, quaternion (-1, 0, 0, 0), torque scale 5).

    python scripts/metaworld_reference.py --out tests/fixtures/metaworld
"""
import argparse
import json
import os

import mujoco
import numpy as np

import metaworld.sawyer_xyz_env as sawyer_xyz_env


def reset_mocap_welds(self):
    for i in range(self.model.eq_data.shape[0]):
        if self.model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
            data = np.zeros(self.model.eq_data.shape[1])
            data[6] = -1.0
            data[10] = 5.0
            self.model.eq_data[i] = data


sawyer_xyz_env.SawyerMocapBase.reset_mocap_welds = reset_mocap_welds

from metaworld.env_dict import ALL_V3_ENVIRONMENTS  # noqa: E402
from metaworld import policies  # noqa: E402

# genflow task -> (Meta-World env, policy, genflow init names, rand vec)
TASKS = {
    "assembly": ("assembly-v3", policies.SawyerAssemblyV3Policy, {"nut": [0.0, 0.6, 0.02], "peg_top": [0.05, 0.8, 0.1]}, ["nut", "peg_top"]),
    "coffee-push": ("coffee-push-v3", policies.SawyerCoffeePushV3Policy, {"mug": [0.05, 0.58, 0.0005], "goal": [-0.02, 0.74, -0.0003]}, ["mug", "goal"]),
    "door-close": ("door-close-v3", policies.SawyerDoorCloseV3Policy, {"door": [0.04, 0.9, 0.15]}, ["door"]),
    "lever-pull": ("lever-pull-v3", policies.SawyerLeverPullV3Policy, {"lever": [-0.05, 0.75, 0.0]}, ["lever"]),
    "stick-pull": ("stick-pull-v3", policies.SawyerStickPullV3Policy, {"stick": [-0.05, 0.6, 0.02], "goal": [0.4, 0.5, 0.02]}, ["stick", "goal"]),
}


def rollout(task, steps, noise, seed):
    name, policy_cls, positions, order = TASKS[task]
    env = ALL_V3_ENVIRONMENTS[name]()
    env._partially_observable = False
    del env.sawyer_observation_space  # recomputed with the goal's bounds
    env._set_task_called = True
    env._freeze_rand_vec = True
    env._last_rand_vec = np.concatenate([np.array(positions[k], dtype=np.float64) for k in order])
    policy = policy_cls()
    rng = np.random.default_rng(seed)
    obs, _ = env.reset()
    # Each observation's second half repeats the step before, and its goal
    # never changes: the fixture keeps the first 18 numbers and one goal.
    current, actions, success = [obs[:18].tolist()], [], [False]
    for _ in range(steps):
        a = np.clip(policy.get_action(obs).astype(np.float64) + rng.normal(0.0, noise, 4), -1.0, 1.0)
        obs, _, _, _, info = env.step(a)
        actions.append(a.tolist())
        current.append(obs[:18].tolist())
        success.append(bool(info["success"]))
    # Numbers are written as repr strings: JSON readers need not round
    # decimal text correctly (serde_json's default does not), and one last
    # bit is enough to part two contact-rich rollouts.
    exact = lambda v: [repr(float(x)) for x in v]
    return {
        "task": task,
        "env": name,
        "positions": {k: exact(v) for k, v in positions.items()},
        "goal": exact(obs[36:]),
        "actions": [exact(a) for a in actions],
        "current": [exact(c) for c in current],
        "success": success,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--noise", type=float, default=0.1)
    ap.add_argument("--tasks", default=",".join(TASKS))
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    for task in args.tasks.split(","):
        ref = rollout(task, args.steps, args.noise, seed=7)
        with open(os.path.join(args.out, f"{task}.json"), "w") as f:
            json.dump(ref, f)
        print(task, "final success", ref["success"][-1])


if __name__ == "__main__":
    main()
