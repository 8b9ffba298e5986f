//! The five Meta-World v3 tasks against real MuJoCo: reset ranges and their
//! resampling rules, the mocap's action semantics at each task's limits,
//! the success criteria at their boundaries, and rollouts held against
//! Meta-World's own (fixtures written by scripts/metaworld_reference.py
//! from metaworld 3.1.1 under MuJoCo 3.17).

// -1.5708 is Meta-World's own door angle (not -pi/2), matched digit for digit.
#![allow(clippy::approx_constant)]

use genflow::env::Env;
use genflow::robots::RobotKind;
use genflow::sim::World;
use genflow::tasks::{ExpertNoise, Init};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;
use std::path::PathBuf;

const TASKS: [&str; 5] = ["assembly", "coffee-push", "door-close", "lever-pull", "stick-pull"];

fn env(task: &str) -> Env {
    Env::new(task, RobotKind::Sawyer).unwrap_or_else(|e| panic!("{task} on the Sawyer (run scripts/setup.sh): {e:#}"))
}

fn pos(env: &Env, name: &str) -> [f64; 3] {
    env.init().positions[name]
}

fn body(env: &Env, name: &str) -> [f64; 3] {
    let w = env.world();
    w.body_pos(w.body_id(name).unwrap())
}

fn site(env: &Env, name: &str) -> [f64; 3] {
    let w = env.world();
    w.site_pos(w.site_id(name).unwrap())
}

fn within(p: [f64; 3], low: [f64; 3], high: [f64; 3]) -> bool {
    (0..3).all(|i| p[i] >= low[i] && p[i] <= high[i])
}

fn near(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() <= tol)
}

fn dist_xy(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn mocap(env: &Env) -> [f64; 3] {
    env.world().data().mocap_pos()[0]
}

/// Meta-World's hand_init_pos (float32 where Meta-World writes float32).
fn hand_init(task: &str) -> [f64; 3] {
    let f = |v: [f32; 3]| v.map(|x| x as f64);
    match task {
        "assembly" => f([0.0, 0.6, 0.2]),
        "coffee-push" => [0.0, 0.4, 0.2],
        "door-close" => f([-0.5, 0.6, 0.2]),
        "lever-pull" => f([0.0, 0.4, 0.2]),
        "stick-pull" => [0.0, 0.6, 0.2],
        _ => unreachable!(),
    }
}

/// Meta-World's hand_low / hand_high per task.
fn hand_limits(task: &str) -> ([f64; 3], [f64; 3]) {
    let low = match task {
        "lever-pull" => [-0.5, 0.40, -0.15],
        "stick-pull" => [-0.5, 0.35, 0.05],
        _ => [-0.5, 0.40, 0.05],
    };
    (low, [0.5, 1.0, 0.5])
}

#[test]
fn reset_ranges_and_placements_hold_over_many_seeds() {
    for task in TASKS {
        let mut env = env(task);
        assert_eq!(env.max_steps(), 500, "{task}: max_path_length");
        assert_eq!(env.task().camera(), "corner", "{task}: camera");
        for seed in 0..60u64 {
            env.reset(seed).unwrap();
            let what = format!("{task} seed {seed}");
            assert_eq!(mocap(&env), hand_init(task), "{what}: mocap at hand_init_pos");
            assert_eq!(env.world().data().mocap_quat()[0], [1.0, 0.0, 1.0, 0.0], "{what}: mocap quaternion");
            let hand = body(&env, "hand");
            assert!(near(hand, hand_init(task), 0.02), "{what}: hand {hand:?} after the 50 reset actions");
            let obs = env.state_obs().expect("Meta-World state");
            assert_eq!(obs.len(), 39, "{what}");
            assert_eq!(obs[0..18], obs[18..36], "{what}: at reset the previous frame is the current one");
            match task {
                "assembly" => {
                    let (nut, goal) = (pos(&env, "nut"), pos(&env, "peg_top"));
                    assert_eq!(nut, [0.0, 0.6, 0.02], "{what}");
                    assert!(within(goal, [-0.1, 0.75, 0.1], [0.1, 0.85, 0.1]), "{what}: goal {goal:?}");
                    assert!(dist_xy(nut, goal) >= 0.1, "{what}: resampled while closer than 0.1");
                    assert!(near(body(&env, "peg"), [goal[0], goal[1], goal[2] - 0.05], 1e-12), "{what}: peg body");
                    assert!(near(obs[4..7].try_into().unwrap(), site(&env, "RoundNut-8"), 0.0), "{what}");
                    assert_eq!(obs[36..39], goal, "{what}: goal in the observation");
                    // The nut (placed after the hand reset) sits where it was put.
                    let q = env.world().data().qpos();
                    assert_eq!([q[9], q[10], q[11]], nut, "{what}: nut joint");
                }
                "coffee-push" => {
                    let (mug, goal) = (pos(&env, "mug"), pos(&env, "goal"));
                    assert!(within(mug, [-0.1, 0.55, -0.001], [0.1, 0.65, 0.001]), "{what}: mug {mug:?}");
                    assert!(within(goal, [-0.05, 0.70, -0.001], [0.05, 0.75, 0.001]), "{what}: goal {goal:?}");
                    assert!(dist_xy(mug, goal) >= 0.15, "{what}: resampled while closer than 0.15");
                    assert!(near(body(&env, "coffee_machine"), [goal[0], goal[1] + 0.22, goal[2]], 1e-12), "{what}: machine");
                    assert_eq!(body(&env, "obj"), mug, "{what}: mug placed");
                    assert_eq!(site(&env, "mug_goal"), goal, "{what}: goal site");
                    assert_eq!(obs[36..39], goal, "{what}");
                }
                "door-close" => {
                    let door = pos(&env, "door");
                    assert!(within(door, [0.0, 0.85, 0.15], [0.1, 0.95, 0.15]), "{what}: door {door:?}");
                    assert_eq!(body(&env, "door"), door, "{what}: door body");
                    let hinge = env.world().joint_qpos_addr(env.world().joint_id("doorjoint").unwrap());
                    assert_eq!(env.world().data().qpos()[hinge], -1.5708, "{what}: door starts open");
                    let goal = [door[0] + 0.2, door[1] - 0.2, door[2]];
                    assert!(near(site(&env, "goal"), goal, 1e-15), "{what}: goal site");
                    assert!(near(obs[36..39].try_into().unwrap(), goal, 1e-15), "{what}");
                }
                "lever-pull" => {
                    let lever = pos(&env, "lever");
                    assert!(within(lever, [-0.1, 0.7, 0.0], [0.1, 0.8, 0.0]), "{what}: lever {lever:?}");
                    assert_eq!(body(&env, "lever"), lever, "{what}: lever body");
                    let goal = [lever[0] + 0.12, lever[1], lever[2] + 0.45];
                    assert!(near(obs[36..39].try_into().unwrap(), goal, 1e-15), "{what}");
                    assert!(near(obs[4..7].try_into().unwrap(), [lever[0] + 0.12, lever[1] - 0.2, 0.25], 1e-3), "{what}: lever end at rest");
                }
                "stick-pull" => {
                    let (stick, goal) = (pos(&env, "stick"), pos(&env, "goal"));
                    assert!(within(stick, [-0.1, 0.55, 0.02], [0.0, 0.65, 0.02]), "{what}: stick {stick:?}");
                    assert!(within(goal, [0.35, 0.45, 0.02], [0.45, 0.55, 0.02]), "{what}: goal {goal:?}");
                    assert!(dist_xy(stick, goal) >= 0.1, "{what}");
                    assert_eq!(body(&env, "stick"), stick, "{what}: stick placed");
                    let w = env.world();
                    let sx = w.joint_qpos_addr(w.joint_id("obj_slidex").unwrap());
                    assert_eq!(w.data().qpos()[sx..sx + 2], [0.0, 0.09], "{what}: kettle slides");
                    assert!(near(site(&env, "insertion"), [0.2, 0.6, 0.132], 1e-9), "{what}: kettle handle");
                    assert_eq!(obs[36..39], goal, "{what}");
                }
                _ => unreachable!(),
            }
        }
        // Over many draws the ranges are covered, not just respected.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let key = match task {
            "assembly" => "peg_top",
            "coffee-push" => "mug",
            "door-close" => "door",
            "lever-pull" => "lever",
            _ => "goal",
        };
        let xs: Vec<f64> = (0..400).map(|_| env.task().sample_init(&mut rng).positions[key][0]).collect();
        let (lo, hi) = xs.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        assert!(hi - lo > 0.08, "{task}: {key} x spans only [{lo}, {hi}]");
    }
}

#[test]
fn corner_camera_shows_the_scene_upright() {
    for task in TASKS {
        let mut env = env(task);
        env.reset(0).unwrap();
        let cam = env.camera(128, 128);
        // A point on the table and one 0.3 m above it: higher in the world
        // is higher in the image (smaller v), and nothing is mirrored: +x
        // of the world (toward the camera's right) keeps its side.
        let (low, high) = (cam.project([0.0, 0.7, 0.0]).unwrap(), cam.project([0.0, 0.7, 0.3]).unwrap());
        assert!(high[1] < low[1] - 10.0, "{task}: up in the world is up in the image: {low:?} {high:?}");
        let (a, b) = (cam.project([-0.2, 0.7, 0.0]).unwrap(), cam.project([0.2, 0.7, 0.0]).unwrap());
        let c = cam.project([0.0, 0.9, 0.0]).unwrap();
        // Seen from the front-left corner: +x runs to the right, +y away (up the image).
        assert!(b[0] > a[0] && c[1] < low[1], "{task}: {a:?} {b:?} {c:?}");
    }
}

#[test]
fn same_seed_same_episode() {
    for task in TASKS {
        let run = || {
            let mut env = env(task);
            env.reset(11).unwrap();
            let mut expert = env.expert(ExpertNoise::COLLECT, 11);
            let mut out = Vec::new();
            for _ in 0..40 {
                let a = env.expert_action(expert.as_mut());
                env.step(&a).unwrap();
                out.extend(env.state_obs().unwrap());
            }
            out
        };
        assert_eq!(run(), run(), "{task}");
    }
}

#[test]
fn mocap_moves_one_hundredth_of_the_action_and_clips_at_the_task_limits() {
    for task in TASKS {
        let (low, high) = hand_limits(task);
        let mut env = env(task);
        env.reset(3).unwrap();
        let mut expected = mocap(&env);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut hit = [[false; 2]; 3];
        for step in 0..200 {
            // Drive into every limit in turn (actions beyond [-1, 1] are
            // clipped first), with random actions in between.
            let a: Vec<f64> = match step {
                0..=39 => vec![-1.6, -1.0, -1.0, 1.0],
                40..=109 => vec![1.0, 1.3, 1.0, -1.0],
                110..=149 => vec![-0.0, -1.0, -2.0, 0.3],
                _ => (0..4).map(|_| rng.random_range(-1.0..1.0)).collect(),
            };
            env.step(&a).unwrap();
            for i in 0..3 {
                expected[i] = (expected[i] + a[i].clamp(-1.0, 1.0) / 100.0).clamp(low[i], high[i]);
            }
            let got = mocap(&env);
            for i in 0..3 {
                assert!((got[i] - expected[i]).abs() < 1e-12, "{task} step {step} axis {i}: mocap {} expected {}", got[i], expected[i]);
                hit[i][0] |= got[i] == low[i];
                hit[i][1] |= got[i] == high[i];
            }
            assert_eq!(env.world().data().mocap_quat()[0], [1.0, 0.0, 1.0, 0.0]);
        }
        // y reaches its low limit and z both of its limits in every task.
        assert!(hit[1][0] && hit[2][0] && hit[2][1], "{task}: limits reached {hit:?}");
    }
}

/// Puts a free body's position so that one of its sites lands at `want`.
fn place_site(world: &mut World, body: &str, site: &str, want: [f64; 3]) {
    let j = free_qpos(world, body);
    let s = world.site_id(site).unwrap();
    for _ in 0..2 {
        world.forward();
        let now = world.site_pos(s);
        let q = world.data_mut().qpos_mut();
        for i in 0..3 {
            q[j + i] += want[i] - now[i];
        }
    }
    world.forward();
}

/// The qpos address of a body's (unnamed) free joint.
fn free_qpos(world: &World, body: &str) -> usize {
    let b = world.body_id(body).unwrap();
    world.joint_qpos_addr(world.model().body_jntadr()[b] as usize)
}

#[test]
fn success_turns_on_exactly_at_the_criterion() {
    let eps = 1e-6;
    // assembly: nut centre within 0.02 xy of the peg top, and below it.
    {
        let mut env = env("assembly");
        env.reset(0).unwrap();
        let top = pos(&env, "peg_top");
        let qadr = free_qpos(env.world(), "RoundNut");
        let at = |env: &mut Env, d: [f64; 3]| {
            let s = env.world().site_id("RoundNut").unwrap();
            for _ in 0..2 {
                env.world_mut().forward();
                let now = env.world().site_pos(s);
                let q = env.world_mut().data_mut().qpos_mut();
                for i in 0..3 {
                    q[qadr + i] += top[i] + d[i] - now[i];
                }
            }
            env.world_mut().forward();
            env.phase().success
        };
        assert!(at(&mut env, [0.02 - eps, 0.0, -0.01]), "inside the xy radius");
        assert!(!at(&mut env, [0.02 + eps, 0.0, -0.01]), "just outside the xy radius");
        assert!(at(&mut env, [0.0, 0.0141, -eps]), "just below the top");
        assert!(!at(&mut env, [0.0, 0.0, eps]), "just above the top");
        assert!(!at(&mut env, [0.0, 0.0, 0.0]), "level with the top is not below it");
        assert!(!at(&mut env, [0.01, 0.0, 0.0]));
    }
    // coffee-push: mug within 0.07 of the target.
    {
        let mut env = env("coffee-push");
        env.reset(0).unwrap();
        let goal = pos(&env, "goal");
        let j = free_qpos(env.world(), "obj");
        for (d, want) in [(0.07 - eps, true), (0.07 + eps, false)] {
            for axis in 0..3 {
                let q = env.world_mut().data_mut().qpos_mut();
                for i in 0..3 {
                    q[j + i] = goal[i] + if i == axis { d } else { 0.0 };
                }
                env.world_mut().forward();
                assert_eq!(env.phase().success, want, "coffee-push: mug {d} from the target along axis {axis}");
            }
        }
    }
    // door-close: handle within 0.08 of the goal; find the hinge angle where
    // the distance is 0.08 and step either side of it.
    {
        let mut env = env("door-close");
        env.reset(0).unwrap();
        let door = pos(&env, "door");
        let goal = [door[0] + 0.2, door[1] - 0.2, door[2]];
        let hinge = env.world().joint_qpos_addr(env.world().joint_id("doorjoint").unwrap());
        let g = env.world().geom_id("handle").unwrap();
        let dist_at = |env: &mut Env, angle: f64| {
            env.world_mut().data_mut().qpos_mut()[hinge] = angle;
            env.world_mut().forward();
            let h = env.world().data().geom_xpos()[g];
            ((h[0] - goal[0]).powi(2) + (h[1] - goal[1]).powi(2) + (h[2] - goal[2]).powi(2)).sqrt()
        };
        assert!(dist_at(&mut env, -1.5708) > 0.08 && dist_at(&mut env, 0.0) < 0.08, "open is far, closed is near");
        let (mut open, mut closed) = (-1.5708, 0.0);
        for _ in 0..60 {
            let mid = 0.5 * (open + closed);
            if dist_at(&mut env, mid) > 0.08 {
                open = mid;
            } else {
                closed = mid;
            }
        }
        dist_at(&mut env, closed + 1e-7);
        assert!(env.phase().success, "door-close just inside 0.08");
        dist_at(&mut env, open - 1e-7);
        assert!(!env.phase().success, "door-close just outside 0.08");
    }
    // lever-pull: lever angle (minus the joint) within pi/24 of pi/2.
    {
        let mut env = env("lever-pull");
        env.reset(0).unwrap();
        let axis = env.world().joint_qpos_addr(env.world().joint_id("LeverAxis").unwrap());
        for (angle, want) in [
            (PI / 2.0 - PI / 24.0 + eps, true),
            (PI / 2.0 - PI / 24.0 - eps, false),
            (PI / 2.0, true),
            (PI / 2.0 + PI / 24.0 - eps, true),
            (PI / 2.0 + PI / 24.0 + eps, false),
            (0.0, false),
        ] {
            env.world_mut().data_mut().qpos_mut()[axis] = -angle;
            env.world_mut().forward();
            assert_eq!(env.phase().success, want, "lever-pull at angle {angle}");
        }
    }
    // stick-pull: handle within 0.12 of the target, with the stick's end past
    // the handle in x and within 0.04 in y, 0.06 in z.
    {
        let mut env = env("stick-pull");
        env.reset(0).unwrap();
        let goal = pos(&env, "goal");
        let sx = env.world().joint_qpos_addr(env.world().joint_id("obj_slidex").unwrap());
        let base = site(&env, "insertion");
        // The handle's height is fixed by the kettle, so the xy distance on
        // the boundary follows from it.
        let dz = base[2] - goal[2];
        let r = (0.12f64 * 0.12 - dz * dz).sqrt();
        let check = |env: &mut Env, handle_dx: f64, end: [f64; 3]| {
            let slide_x = env.world().data().qpos()[sx];
            let now = site(env, "insertion");
            env.world_mut().data_mut().qpos_mut()[sx] = slide_x + goal[0] - handle_dx - now[0];
            env.world_mut().data_mut().qpos_mut()[sx + 1] += goal[1] - now[1];
            env.world_mut().forward();
            let h = site(env, "insertion");
            place_site(env.world_mut(), "stick", "stick_end", [h[0] + end[0], h[1] + end[1], h[2] + end[2]]);
            env.phase().success
        };
        assert!(check(&mut env, r - eps, [0.01, 0.0, 0.0]), "handle inside 0.12, stick in");
        assert!(!check(&mut env, r + eps, [0.01, 0.0, 0.0]), "handle just outside 0.12");
        assert!(check(&mut env, 0.0, [eps, 0.0, 0.0]), "stick end just past the handle");
        assert!(!check(&mut env, 0.0, [-eps, 0.0, 0.0]), "stick end just short of the handle");
        assert!(check(&mut env, 0.0, [0.01, 0.04 - eps, 0.0]));
        assert!(!check(&mut env, 0.0, [0.01, 0.04 + eps, 0.0]), "stick beside the handle in y");
        assert!(check(&mut env, 0.0, [0.01, 0.0, -0.06 + eps]));
        assert!(!check(&mut env, 0.0, [0.01, 0.0, -0.06 - eps]), "stick below the handle");
    }
}

/// A Meta-World rollout; its numbers are repr strings, read with Rust's
/// correctly rounded parser so every bit survives.
#[test]
fn random_actions_do_not_succeed_and_episodes_last_500_steps() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for task in TASKS {
        let mut env = env(task);
        env.reset(21).unwrap();
        let mut steps = 0;
        loop {
            let a: Vec<f64> = (0..4).map(|_| rng.random_range(-1.0..=1.0)).collect();
            steps += 1;
            let info = env.step(&a).unwrap();
            assert!(!info.phase.success, "{task}: random actions succeeded at step {steps}");
            if info.done {
                break;
            }
        }
        assert_eq!(steps, 500, "{task}: an episode ends at max_path_length");
    }
}

/// The phase signals along an expert episode: the gripper comes to the
/// object (d_grip small) and the sub-goal (grasp or contact) holds before
/// the task is complete.
#[test]
fn expert_episodes_reach_the_subgoal_before_success() {
    for task in TASKS {
        let mut env = env(task);
        let start = env.reset(2).unwrap();
        let mut expert = env.expert(ExpertNoise::NONE, 2);
        let (mut first_subgoal, mut min_d) = (None, start.d_grip);
        let mut t = 0;
        let done = loop {
            let a = env.expert_action(expert.as_mut());
            t += 1;
            let info = env.step(&a).unwrap();
            min_d = min_d.min(info.phase.d_grip);
            if info.phase.subgoal && first_subgoal.is_none() {
                first_subgoal = Some(t);
                // Grasps and the mug and lever contacts happen at the point
                // d_grip measures; the door may be pushed anywhere on its panel.
                if task != "door-close" {
                    assert!(info.phase.d_grip < 0.12, "{task}: sub-goal with the gripper {} m away", info.phase.d_grip);
                }
            }
            if info.done {
                break info.phase.success;
            }
        };
        assert!(done, "{task}: the expert succeeds without noise");
        let s = first_subgoal.unwrap_or_else(|| panic!("{task}: no sub-goal in the episode"));
        assert!(s < t, "{task}: sub-goal at {s}, success at {t}");
        assert!(min_d < start.d_grip * 0.5 && start.d_grip > 0.1, "{task}: d_grip {} at reset, at least {min_d}", start.d_grip);
    }
}

#[derive(serde::Deserialize)]
struct Reference {
    positions: std::collections::BTreeMap<String, Vec<String>>,
    goal: Vec<String>,
    actions: Vec<Vec<String>>,
    current: Vec<Vec<String>>,
    success: Vec<bool>,
}

fn exact(v: &[String]) -> Vec<f64> {
    v.iter().map(|x| x.parse::<f64>().unwrap_or_else(|e| panic!("fixture number {x:?}: {e}"))).collect()
}

/// The same start and actions as a Meta-World rollout give the same 39-D
/// observations and success flags, step for step (bit for bit but for the
/// last digit), contacts and grasps included.
#[test]
fn rollouts_match_metaworld_step_for_step() {
    for task in TASKS {
        let file = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("tests/fixtures/metaworld/{task}.json"));
        let text = std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let r: Reference = serde_json::from_str(&text).unwrap();
        let mut env = env(task);
        let positions = r.positions.iter().map(|(k, v)| (k.clone(), exact(v).try_into().unwrap())).collect();
        env.reset_to(&Init { positions }).unwrap();
        let goal = exact(&r.goal);
        let current: Vec<Vec<f64>> = r.current.iter().map(|c| exact(c)).collect();
        let mut prev = current[0].clone();
        for (t, cur) in current.iter().enumerate() {
            if t > 0 {
                env.step(&exact(&r.actions[t - 1])).unwrap();
            }
            let ours = env.state_obs().unwrap();
            let want: Vec<f64> = cur.iter().chain(prev.iter()).chain(goal.iter()).copied().collect();
            // Meta-World's lever-pull reset observation comes from kinematics
            // one physics step old (its reset_model moves the lever without
            // mj_forward); genflow's is current. That shows in the first
            // observation and in the previous-frame half of the second only.
            let tol = |i: usize| if task == "lever-pull" && (t == 0 || (t == 1 && (18..36).contains(&i))) { 1e-3 } else { 1e-12 };
            for i in 0..39 {
                assert!((ours[i] - want[i]).abs() <= tol(i), "{task} step {t} obs[{i}]: genflow {} Meta-World {}", ours[i], want[i]);
            }
            assert_eq!(env.phase().success, r.success[t], "{task} step {t}: success flag");
            prev = cur.clone();
        }
        assert!(r.success.iter().any(|&s| s), "{task}: the reference reaches success");
    }
}

#[test]
fn rollout_dump_has_the_state_observation() {
    let dir = std::env::temp_dir().join(format!("genflow-mw-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let init = dir.join("init.yaml");
    std::fs::write(&init, "positions:\n  lever: [0.05, 0.72, 0.0]\n").unwrap();
    let actions = dir.join("a.npy");
    genflow::io::write_npy_f64(&actions, &[6, 4], &vec![0.3; 24]).unwrap();
    let dump = dir.join("d.npz");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_genflow"))
        .args(["envs", "rollout", "--task", "lever-pull", "--robot", "sawyer", "--init"])
        .arg(&init)
        .arg("--actions")
        .arg(&actions)
        .arg("--dump")
        .arg(&dump)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut npz = genflow::io::NpzReader::open(&dump).unwrap();
    let (obs, shape) = npz.f64("state_obs").unwrap();
    assert_eq!(shape, vec![7, 39]);
    // The goal is the lever base + (0.12, 0, 0.45) in every row.
    for row in obs.chunks(39) {
        assert!((row[36] - 0.17).abs() < 1e-12 && (row[37] - 0.72).abs() < 1e-12 && (row[38] - 0.45).abs() < 1e-12, "{:?}", &row[36..]);
    }
    // Each row's previous frame is the row before's current frame.
    for t in 1..7 {
        assert_eq!(obs[t * 39 + 18..t * 39 + 36], obs[(t - 1) * 39..(t - 1) * 39 + 18]);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
