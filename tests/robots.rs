//! The embodiments against real MuJoCo: the Sawyer's Meta-World mocap
//! semantics, the sphere's weld grasp and the UR5's inverse kinematics.

use genflow::robots::{Robot, Sawyer, SawyerLimits, Sphere, Ur5};
use genflow::sim::World;
use genflow::tasks::{asset, metaworld_asset};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn sawyer_mocap_moves_one_hundredth_of_the_action_per_step_and_clips() {
    let mut world = World::from_file(metaworld_asset("sawyer_xyz/sawyer_reach_v3.xml")).expect("Meta-World reach scene (run scripts/setup.sh)");
    let limits = SawyerLimits::default();
    let mut robot = Sawyer::new(&mut world, limits).unwrap();
    robot.reset(&mut world, Some([0.0, 0.6, 0.2])).unwrap();
    assert_eq!(robot.mocap_pos(&world), [0.0, 0.6, 0.2]);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut expected = robot.mocap_pos(&world);
    for step in 0..120 {
        // Large actions drive into the limits; some exceed [-1, 1] and must be clipped first.
        let a: Vec<f64> = if step < 60 { vec![1.7, 0.2, 1.0, 1.0] } else { (0..4).map(|_| rng.random_range(-1.0..1.0)).collect() };
        robot.apply_action(&mut world, &a).unwrap();
        for i in 0..3 {
            expected[i] = (expected[i] + a[i].clamp(-1.0, 1.0) / 100.0).clamp(limits.low[i], limits.high[i]);
        }
        let got = robot.mocap_pos(&world);
        for i in 0..3 {
            assert!((got[i] - expected[i]).abs() < 1e-12, "step {step} axis {i}: mocap {} expected {}", got[i], expected[i]);
        }
        if step == 59 {
            assert_eq!(got[0], limits.high[0], "x clipped at the hand limit");
            assert_eq!(got[2], limits.high[2], "z clipped at the hand limit");
        }
    }
    // The hand follows its mocap target (in the middle of the workspace).
    robot.reset(&mut world, Some([0.0, 0.6, 0.2])).unwrap();
    for _ in 0..10 {
        robot.apply_action(&mut world, &[0.5, 0.0, 0.0, -1.0]).unwrap();
    }
    for _ in 0..40 {
        robot.apply_action(&mut world, &[0.0, 0.0, 0.0, -1.0]).unwrap();
    }
    let hand = world.body_pos(world.body_id("hand").unwrap());
    let m = robot.mocap_pos(&world);
    let lag = ((hand[0] - m[0]).powi(2) + (hand[1] - m[1]).powi(2) + (hand[2] - m[2]).powi(2)).sqrt();
    assert!(lag < 0.01, "hand is {lag:.4} m from its mocap target");
    assert!(robot.gripper_opening(&world) > 0.5, "gripper opened with action -1");
    assert!(robot.apply_action(&mut world, &[0.0; 3]).is_err(), "a 3-number action is rejected");
}

#[test]
fn sphere_grasp_holds_the_object_without_a_jump() {
    let mut world = World::from_file(asset("scenes/pick_n_place_sphere.xml")).unwrap();
    let mug = world.body_id("mug").unwrap();
    let mut robot = Sphere::new(&world).unwrap();
    // Start right above the mug top (mug at its default pose).
    let top = world.body_pos(mug)[2] + 0.045;
    let m = world.body_pos(mug);
    robot.reset(&mut world, Some([m[0], m[1], top + 0.04])).unwrap();
    for _ in 0..3 {
        robot.apply_action(&mut world, &[0.0, 0.0, -0.6, 1.0]).unwrap();
    }
    assert!(robot.is_grasping(&world, mug), "touching the mug with grasp on takes it");
    assert!(robot.touched_bodies(&world).contains(&mug));
    let before = world.body_pos(mug);
    for _ in 0..6 {
        robot.apply_action(&mut world, &[0.0, 0.0, 1.0, 1.0]).unwrap();
    }
    let after = world.body_pos(mug);
    assert!(after[2] - before[2] > 0.1, "the mug was lifted: {before:?} -> {after:?}");
    assert!((after[0] - before[0]).abs() < 0.01 && (after[1] - before[1]).abs() < 0.01, "no sideways jump");
    robot.apply_action(&mut world, &[0.0, 0.0, 0.0, -1.0]).unwrap();
    assert!(!robot.is_grasping(&world, mug), "grasp off releases");
    for _ in 0..5 {
        robot.apply_action(&mut world, &[0.0, 0.0, 0.0, -1.0]).unwrap();
    }
    assert!(world.body_pos(mug)[2] < after[2] - 0.05, "the released mug falls");
}

#[test]
fn ur5_ik_reaches_100_random_reachable_poses() {
    let mut world = World::from_file(asset("scenes/pick_n_place_ur5.xml")).unwrap();
    let mut robot = Ur5::new(&world).unwrap();
    robot.reset(&mut world, None).unwrap();
    let ik = robot.ik().clone();
    let home = ik.joint_positions(&world);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut worst_p, mut worst_r) = (0.0f64, 0.0f64);
    for i in 0..100 {
        // A reachable pose: forward kinematics of a random configuration
        // around home (the arm's working region over the table).
        let q: Vec<f64> = home.iter().map(|h| h + rng.random_range(-0.6..0.6)).collect();
        let target = ik.forward(&mut world, &q);
        let sol = ik.solve(&mut world, &home, &target);
        let reached = ik.forward(&mut world, &sol.q);
        let ep = (reached.position - target.position).norm();
        let er = reached.rotation.angle_to(&target.rotation);
        worst_p = worst_p.max(ep);
        worst_r = worst_r.max(er);
        assert!(ep < 0.002 && er < 1f64.to_radians(), "pose {i}: {:.2} mm, {:.3} deg after {} iterations", ep * 1e3, er.to_degrees(), sol.iterations);
    }
    eprintln!("IK worst error over 100 poses: {:.3} mm, {:.4} deg", worst_p * 1e3, worst_r.to_degrees());
    // The solver left the simulation state alone.
    assert_eq!(ik.joint_positions(&world), home);
}

#[test]
fn ur5_follows_cartesian_actions() {
    let mut world = World::from_file(asset("scenes/pick_n_place_ur5.xml")).unwrap();
    let mut robot = Ur5::new(&world).unwrap();
    robot.reset(&mut world, Some([0.5, 0.0, 0.25])).unwrap();
    let start = robot.ee_pose(&world);
    assert!((start.position - Vector3::new(0.5, 0.0, 0.25)).norm() < 0.002, "reset puts the tool at the start: {:?}", start.position);
    for _ in 0..5 {
        robot.apply_action(&mut world, &[1.0, 0.0, -0.5, 0.0, 0.0, 0.0, -1.0]).unwrap();
    }
    for _ in 0..3 {
        robot.apply_action(&mut world, &[0.0; 7].iter().copied().chain([-1.0]).take(7).collect::<Vec<_>>()).unwrap();
    }
    let end = robot.ee_pose(&world);
    let moved = end.position - start.position;
    assert!((moved - Vector3::new(0.15, 0.0, -0.075)).norm() < 0.01, "moved {moved:?}");
    assert!(end.rotation.angle_to(&start.rotation) < 2f64.to_radians(), "orientation held");
    let _ = UnitQuaternion::<f64>::identity();
}

/// The UR5 pressed down onto the mug's rim: the command cannot wind up
/// (the tool rises as soon as it is told to), and the mug is neither
/// pushed through the table nor thrown.
#[test]
fn ur5_pressing_on_the_mug_does_not_wind_up_or_sink_it() {
    use genflow::env::Env;
    let mut env = Env::new("pick-n-place", genflow::robots::RobotKind::Ur5).unwrap();
    env.reset(3).unwrap();
    let mug = env.world().body_pos(env.task().object_bodies()[0]);
    // Over the mug with the fingers across its rim (3 cm off its axis along the
    // closing axis, world x), then straight down for 15 steps.
    drive_tool_toward(&mut env, [mug[0] + 0.03, mug[1], 0.2], 25);
    let mut blocked_at = 0.0;
    for _ in 0..15 {
        let info = env.step(&[0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0]).unwrap();
        assert!(!info.mishap.any(), "pressing on the rim: {:?}", info.mishap);
        blocked_at = env.robot().ee_pose(env.world()).position.z;
    }
    let mug_now = env.world().body_pos(env.task().object_bodies()[0]);
    assert!(mug_now[2] > mug[2] - 0.005, "the mug stays on the table top: z {:.4} from {:.4}", mug_now[2], mug[2]);
    assert!(blocked_at > 0.09, "the finger rests on the rim (tool at z {blocked_at:.3})");
    // One step up moves the tool up at once: nothing wound up below it.
    env.step(&[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0]).unwrap();
    let up = env.robot().ee_pose(env.world()).position.z - blocked_at;
    // (Before the command was anchored to the measured pose it did not rise at
    // all: the target had run 11 cm below, to the old tool floor.)
    assert!(up > 0.01, "one step up after 15 blocked steps down rose {up:.4} m");
}

/// A grasp is both pads pressing on the mug from either side. Closed
/// fingers pressed on the mug's top touch it with both pads, and used to
/// count as a grasp: the quickstart's UR5 policy was paid the sub-goal for
/// that (the tool 5-7 cm above the mug's centre, the gripper closed) and
/// learned to press on the top and drag the mug over.
#[test]
fn ur5_grasps_with_the_pads_either_side_not_on_the_top() {
    use genflow::env::Env;
    let mut env = Env::new("pick-n-place", genflow::robots::RobotKind::Ur5).unwrap();
    let mug_body = env.task().object_bodies()[0];
    env.reset(3).unwrap();
    let mug = env.world().body_pos(mug_body);
    // Closed above the mug, then down onto its top.
    drive_tool_with_gripper(&mut env, [mug[0], mug[1], 0.2], 25, 1.0);
    drive_tool_with_gripper(&mut env, [mug[0], mug[1], 0.03], 12, 1.0);
    let tool_z = env.robot().ee_pose(env.world()).position.z;
    assert!(tool_z > mug[2] + 0.04, "the closed fingers rest on the top (tool at z {tool_z:.3})");
    assert!(env.robot().touched_bodies(env.world()).contains(&mug_body), "the pads touch the mug's top");
    assert!(!env.robot().is_grasping(env.world(), mug_body), "pads on the top are not a grasp");
    // Open above the mug, down to its middle, close, lift.
    env.reset(3).unwrap();
    drive_tool_toward(&mut env, [mug[0], mug[1], 0.2], 25);
    drive_tool_toward(&mut env, [mug[0], mug[1], mug[2] + 0.01], 12);
    drive_tool_with_gripper(&mut env, [mug[0], mug[1], mug[2] + 0.01], 4, 1.0);
    assert!(env.robot().is_grasping(env.world(), mug_body), "pads either side of the mug grasp it");
    drive_tool_with_gripper(&mut env, [mug[0], mug[1], 0.2], 8, 1.0);
    let lifted = env.world().body_pos(mug_body)[2];
    assert!(lifted > mug[2] + 0.08 && env.robot().is_grasping(env.world(), mug_body), "the grasp lifts the mug to z {lifted:.3}");
}

/// A mug grasped with the tool at its floor stays a grasp at every step of a
/// full-speed lift. A held mug's zero-depth pad contacts now and then drop
/// out of MuJoCo's contact list or come back with the normal reversed; a
/// test judged at one instant and on the normal's sign failed for a step in
/// mid-air on starts 3, 4 and 5.
#[test]
fn ur5_grasp_holds_through_a_fast_lift() {
    use genflow::env::Env;
    let mut env = Env::new("pick-n-place", genflow::robots::RobotKind::Ur5).unwrap();
    let mug_body = env.task().object_bodies()[0];
    for seed in [3, 4, 5, 6] {
        env.reset(seed).unwrap();
        let mug = env.world().body_pos(mug_body);
        drive_tool_toward(&mut env, [mug[0], mug[1], 0.2], 25);
        // Down as a saturated policy goes: to the floor, still pushing.
        drive_tool_toward(&mut env, [mug[0], mug[1], 0.0], 12);
        drive_tool_with_gripper(&mut env, [mug[0], mug[1], 0.0], 4, 1.0);
        assert!(env.robot().is_grasping(env.world(), mug_body), "start {seed}: the pads close on the mug");
        for step in 0..6 {
            let tool = env.robot().ee_pose(env.world()).position;
            drive_tool_with_gripper(&mut env, [tool.x, tool.y, tool.z + 0.03], 1, 1.0);
            let z = env.world().body_pos(mug_body)[2];
            assert!(env.robot().is_grasping(env.world(), mug_body), "start {seed}, lift step {step}: the mug at z {z:.3} is held but not a grasp");
        }
        assert!(env.world().body_pos(mug_body)[2] > mug[2] + 0.15, "start {seed}: the mug rose with the tool");
    }
}

/// The tool floor keeps the fingertips off the table however hard the
/// policy pushes down.
#[test]
fn ur5_fingertips_stay_above_the_table() {
    use genflow::env::Env;
    let mut env = Env::new("pick-n-place", genflow::robots::RobotKind::Ur5).unwrap();
    env.reset(3).unwrap();
    // Away from the mug and the plate.
    for _ in 0..40 {
        let ee = env.robot().ee_pose(env.world()).position;
        let a: Vec<f64> = [(0.3 - ee.x) / 0.03, (-0.3 - ee.y) / 0.03, -1.0].iter().map(|v| v.clamp(-1.0, 1.0)).chain([0.0, 0.0, 0.0, 1.0]).collect();
        env.step(&a).unwrap();
    }
    let z = env.robot().ee_pose(env.world()).position.z;
    assert!(z > 0.025 && z < 0.04, "tool centre at z {z:.4}: the fingertips (2.5 cm below it) stay above the table top");
    let table = env.world().geom_id("table_top").unwrap();
    for c in env.world().contacts() {
        let touches_table = c.geom[0] as usize == table || c.geom[1] as usize == table;
        let robot = [c.geom[0], c.geom[1]].iter().any(|&g| env.robot().bodies().contains(&env.world().geom_body(g as usize)));
        assert!(!(touches_table && robot), "the gripper touches the table");
    }
}

/// The gripper closes at a limited rate: one control period closes it
/// less than half way, three close it.
#[test]
fn ur5_gripper_closes_over_a_quarter_second() {
    let mut world = World::from_file(asset("scenes/pick_n_place_ur5.xml")).unwrap();
    let mut robot = Ur5::new(&world).unwrap();
    robot.reset(&mut world, Some([0.45, 0.2, 0.25])).unwrap();
    assert!(robot.gripper_opening(&world) > 0.99);
    let close = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    robot.apply_action(&mut world, &close).unwrap();
    let after_one = robot.gripper_opening(&world);
    robot.apply_action(&mut world, &close).unwrap();
    robot.apply_action(&mut world, &close).unwrap();
    let after_three = robot.gripper_opening(&world);
    assert!(after_one > 0.5, "opening {after_one:.3} after one 0.1 s period");
    assert!(after_three < 0.05, "opening {after_three:.3} after three periods");
}

/// The mishap monitor sees an object thrown and one pushed into the table.
#[test]
fn mishaps_are_detected() {
    use genflow::env::Env;
    let mut env = Env::new("pick-n-place", genflow::robots::RobotKind::Ur5).unwrap();
    env.reset(3).unwrap();
    let quiet = env.step(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]).unwrap();
    assert!(!quiet.mishap.any(), "a resting mug: {:?}", quiet.mishap);
    // Throw the mug sideways at 3 m/s.
    let mug_joint = env.world().joint_id("mug_free").unwrap();
    let dof = env.world().joint_dof_addr(mug_joint);
    env.world_mut().data_mut().qvel_mut()[dof + 1] = 3.0;
    let thrown = env.step(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]).unwrap();
    assert!(thrown.mishap.launched && !thrown.mishap.sunk, "{:?}", thrown.mishap);
    // Press the plate (a mocap body, so nothing stops it) 3 cm into the mug's top.
    env.reset(3).unwrap();
    let mug = env.world().body_pos(env.task().object_bodies()[0]);
    let plate = env.world().body_id("plate").unwrap();
    let mocap = env.world().model().body_mocapid()[plate] as usize;
    env.world_mut().data_mut().mocap_pos_mut()[mocap] = [mug[0], mug[1], 2.0 * 0.045 + 0.005 - 0.03];
    env.world_mut().forward();
    let sunk = env.step(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]).unwrap();
    assert!(sunk.mishap.sunk, "{:?}", sunk.mishap);
}

/// Sent beyond its reach (the workspace box's far corners, above its
/// reach at the far side), the UR5 stops at the edge of what it can reach
/// with the tool still pointing down, and comes back when told to. Before,
/// the damped IK's compromise tilted the tool and folded the arm over the
/// table's edge, the tool 5-12 cm below the table top and stuck there.
#[test]
fn ur5_stops_at_the_edge_of_its_reach() {
    use genflow::env::Env;
    let mut env = Env::new("pick-n-place", genflow::robots::RobotKind::Ur5).unwrap();
    for (i, goal) in [[0.95, -0.55, 0.03], [0.95, 0.55, 0.3], [0.95, 0.0, 0.3], [0.6, 0.45, 0.55], [0.7, 0.0, 0.55]].into_iter().enumerate() {
        env.reset(3 + i as u64).unwrap();
        let start = env.robot().ee_pose(env.world()).rotation;
        let lowest = drive_tool_toward(&mut env, goal, 40);
        let far = env.robot().ee_pose(env.world());
        assert!(lowest > 0.02, "sent to {goal:?}: the tool dropped to z {lowest:.3}");
        assert!(far.rotation.angle_to(&start) < 3f64.to_radians(), "sent to {goal:?}: the tool tilted {:.1} degrees", far.rotation.angle_to(&start).to_degrees());
        drive_tool_toward(&mut env, [0.5, 0.0, 0.2], 40);
        let back = env.robot().ee_pose(env.world()).position;
        assert!((back - Vector3::new(0.5, 0.0, 0.2)).norm() < 0.01, "sent to {goal:?} and back: the tool is at {back:?}");
    }
}

/// `steps` UR5 actions that move the tool straight toward `goal` (at most
/// 3 cm per step, rotation held, gripper open); the lowest tool height seen.
fn drive_tool_toward(env: &mut genflow::env::Env, goal: [f64; 3], steps: usize) -> f64 {
    drive_tool_with_gripper(env, goal, steps, -1.0)
}

/// The same with the gripper command `grip` (-1 open, 1 close).
fn drive_tool_with_gripper(env: &mut genflow::env::Env, goal: [f64; 3], steps: usize, grip: f64) -> f64 {
    let mut lowest = f64::INFINITY;
    for _ in 0..steps {
        let ee = env.robot().ee_pose(env.world()).position;
        let a: Vec<f64> = (0..3).map(|k| ((goal[k] - ee[k]) / 0.03).clamp(-1.0, 1.0)).chain([0.0, 0.0, 0.0, grip]).collect();
        env.step(&a).unwrap();
        lowest = lowest.min(env.robot().ee_pose(env.world()).position.z);
    }
    lowest
}
