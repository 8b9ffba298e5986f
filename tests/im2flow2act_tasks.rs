//! The Im2Flow2Act tasks (pick-n-place's success test, opening, pouring,
//! folding) and pivoting, against real MuJoCo: each task's success measure
//! on hand-set states.

use genflow::env::Env;
use genflow::robots::RobotKind;
use genflow::tasks::{folding, opening, pouring, ExpertNoise, Init};
use genflow::sim::World;

fn init(pairs: &[(&str, [f64; 3])]) -> Init {
    let mut init = Init::default();
    for (k, v) in pairs {
        init.positions.insert(k.to_string(), *v);
    }
    init
}

#[test]
fn drawer_travel_is_measured_along_the_drawers_own_axis() {
    let mut env = Env::new("opening", RobotKind::Sphere).unwrap();
    let gauge = opening::DrawerGauge::new(env.world()).unwrap();
    let slide = {
        let w = env.world();
        w.joint_qpos_addr(w.joint_id("drawer_slide").unwrap())
    };
    let set = |env: &mut Env, q: f64| {
        env.world_mut().data_mut().qpos_mut()[slide] = q;
        env.world_mut().forward();
    };
    for (yaw, pos) in [(1.2_f64, [0.5, -0.35, 0.08]), (std::f64::consts::FRAC_PI_2, [0.6, -0.38, 0.16]), (0.3, [0.55, -0.2, 0.1])] {
        env.reset_to(&init(&[("cabinet", pos), ("drawer_axis", [2.0 * yaw.cos(), 2.0 * yaw.sin(), 0.0])])).unwrap();
        let axis = gauge.axis(env.world());
        assert!((axis[0] - yaw.cos()).abs() < 1e-9 && (axis[1] - yaw.sin()).abs() < 1e-9, "axis {axis:?} for yaw {yaw}");
        assert!(gauge.travel(env.world()).abs() < 1e-9, "a closed drawer has travelled {}", gauge.travel(env.world()));
        let handle = env.world().site_id("handle").unwrap();
        let before = env.world().site_pos(handle);
        set(&mut env, 0.07);
        let after = env.world().site_pos(handle);
        // The handle moved 0.07 m in the world, all of it along the axis.
        let moved: f64 = (0..3).map(|i| (after[i] - before[i]).powi(2)).sum::<f64>().sqrt();
        assert!((moved - 0.07).abs() < 1e-9);
        assert!((gauge.travel(env.world()) - 0.07).abs() < 1e-9, "travel {} at slide 0.07", gauge.travel(env.world()));
        assert!(!env.phase().success, "0.07 m open is not open enough");
        set(&mut env, 0.099);
        assert!(!env.phase().success, "0.099 m is under the 0.10 m threshold");
        set(&mut env, 0.101);
        assert!(env.phase().success, "0.101 m open counts as open (yaw {yaw})");
    }
    // A bad axis is refused with the key named.
    let err = env.reset_to(&init(&[("cabinet", [0.5, -0.35, 0.08]), ("drawer_axis", [0.0, 0.0, 1.0])])).unwrap_err();
    assert!(format!("{err:#}").contains("drawer_axis"), "{err:#}");
}

#[test]
fn drawer_gauge_needs_the_opening_objects() {
    let world = World::from_file(genflow::tasks::asset("scenes/pick_n_place_sphere.xml")).unwrap();
    let err = opening::DrawerGauge::new(&world).err().expect("pick-n-place has no cabinet");
    assert!(err.to_string().contains("cabinet"), "{err}");
}

/// Puts water ball `i` at `p` (at rest).
fn place_ball(env: &mut Env, i: usize, p: [f64; 3]) {
    let w = env.world_mut();
    let a = w.joint_qpos_addr(w.joint_id(&format!("water{i}_free")).unwrap());
    let q = w.data_mut().qpos_mut();
    q[a..a + 3].copy_from_slice(&p);
    q[a + 3..a + 7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
    w.forward();
}

/// Sets the mug's pose: centre and a turn about world x (radians).
fn place_mug(env: &mut Env, c: [f64; 3], roll: f64) {
    let w = env.world_mut();
    let a = w.joint_qpos_addr(w.joint_id("mug_free").unwrap());
    let q = w.data_mut().qpos_mut();
    q[a..a + 3].copy_from_slice(&c);
    q[a + 3..a + 7].copy_from_slice(&[(roll / 2.0).cos(), (roll / 2.0).sin(), 0.0, 0.0]);
    w.forward();
}

#[test]
fn a_mug_on_the_plate_counts_only_standing() {
    let mut env = Env::new("pick-n-place", RobotKind::Ur5).unwrap();
    let plate = [0.5, 0.28, 0.005];
    env.reset_to(&init(&[("mug", [0.6, -0.05, 0.045]), ("plate", plate)])).unwrap();
    assert!(!env.phase().success, "the mug starts away from the plate");
    // Standing on the plate (its top at 0.01 m), then leaning 20 degrees: success.
    place_mug(&mut env, [plate[0], plate[1], 0.01 + 0.045], 0.0);
    assert!(env.phase().success, "standing on the plate");
    place_mug(&mut env, [plate[0], plate[1], 0.01 + 0.045], 20f64.to_radians());
    assert!(env.phase().success, "leaning 20 degrees");
    // Leaning 40 degrees, or lying on its side on the table beside the plate,
    // is not: the lying mug's bottom is less than 0.03 m above the plate's top.
    place_mug(&mut env, [plate[0], plate[1], 0.01 + 0.045], 40f64.to_radians());
    assert!(!env.phase().success, "leaning 40 degrees");
    place_mug(&mut env, [plate[0], plate[1] - 0.095, 0.033], 90f64.to_radians());
    let w = env.world();
    let above = w.site_pos(w.site_id("mug_bottom").unwrap())[2] - w.site_pos(w.site_id("plate_top").unwrap())[2];
    assert!(above < 0.03, "lying down, the bottom is {above} m above the plate");
    assert!(!env.phase().success, "lying on its side beside the plate");
}

#[test]
fn water_is_counted_in_the_bowl_on_a_hand_placed_state() {
    let mut env = Env::new("pouring", RobotKind::Sphere).unwrap();
    let bowl = [0.55, 0.25, 0.0];
    env.reset_to(&init(&[("mug", [0.5, -0.05, 0.045]), ("bowl", bowl)])).unwrap();
    let gauge = pouring::WaterGauge::new(env.world()).unwrap();
    assert_eq!(gauge.count(env.world()), 0, "all the water starts in the mug");
    assert!(gauge.tilt(env.world()) < 1e-9);
    // Five balls on the bowl's floor, spread inside its radius.
    let inside = [[0.0, 0.0], [0.05, 0.0], [-0.05, 0.03], [0.0, -0.07], [0.06, 0.05]];
    for (i, o) in inside.iter().enumerate() {
        place_ball(&mut env, i, [bowl[0] + o[0], bowl[1] + o[1], 0.016]);
    }
    // Outside: on the table beside the bowl, on the rim's far side, above the rim.
    place_ball(&mut env, 5, [bowl[0] + 0.15, bowl[1], 0.007]);
    place_ball(&mut env, 6, [bowl[0], bowl[1] + 0.105, 0.007]);
    place_ball(&mut env, 7, [bowl[0], bowl[1], 0.09]);
    assert_eq!(gauge.count(env.world()), 5);
    assert!((gauge.fraction(env.world()) - 5.0 / 12.0).abs() < 1e-12);
    // Balls still inside the mug do not count, even with the mug in the bowl.
    place_mug(&mut env, [bowl[0] + 0.04, bowl[1] - 0.03, 0.06], 0.0);
    place_ball(&mut env, 8, [bowl[0] + 0.04, bowl[1] - 0.03, 0.035]);
    assert!(gauge.in_mug(env.world(), env.world().body_pos(env.world().body_id("water8").unwrap())));
    assert_eq!(gauge.count(env.world()), 5, "a ball inside the mug is not in the bowl");
}

#[test]
fn pouring_success_needs_the_mug_over_the_bowl_tilted_and_half_the_water_in() {
    let mut env = Env::new("pouring", RobotKind::Ur5).unwrap();
    let bowl = [0.55, 0.25, 0.0];
    env.reset_to(&init(&[("mug", [0.5, -0.05, 0.045]), ("bowl", bowl)])).unwrap();
    let gauge = pouring::WaterGauge::new(env.world()).unwrap();
    for i in 0..6 {
        place_ball(&mut env, i, [bowl[0] - 0.05 + 0.02 * i as f64, bowl[1], 0.016]);
    }
    // Tilted 70 degrees toward the bowl, 0.02 m off its centre in x.
    let roll = -70f64.to_radians();
    place_mug(&mut env, [bowl[0] + 0.02, bowl[1] - 0.12, 0.15], roll);
    assert!((gauge.tilt(env.world()) - 70f64.to_radians()).abs() < 1e-9, "tilt {}", gauge.tilt(env.world()));
    assert!(env.phase().success, "6 of 12 balls in, mug over the bowl and tilted");
    place_mug(&mut env, [bowl[0] + 0.08, bowl[1] - 0.12, 0.15], roll);
    assert!(!env.phase().success, "0.08 m off in x is not over the bowl");
    place_mug(&mut env, [bowl[0] + 0.02, bowl[1] - 0.12, 0.15], -50f64.to_radians());
    assert!(!env.phase().success, "50 degrees is not tilted enough");
    place_mug(&mut env, [bowl[0] + 0.02, bowl[1] - 0.12, 0.15], roll);
    place_ball(&mut env, 5, [bowl[0] + 0.2, bowl[1], 0.007]);
    assert!(!env.phase().success, "5 of 12 is under half the water");
}

#[test]
fn the_pouring_expert_pours_at_least_half_the_water_on_both_robots() {
    for robot in [RobotKind::Sphere, RobotKind::Ur5] {
        let mut env = Env::new("pouring", robot).unwrap();
        let gauge = pouring::WaterGauge::new(env.world()).unwrap();
        for seed in 0..3 {
            env.reset(seed).unwrap();
            let mut expert = env.expert(ExpertNoise::COLLECT, seed);
            let info = loop {
                let a = env.expert_action(expert.as_mut());
                let info = env.step(&a).unwrap();
                if info.done {
                    break info;
                }
            };
            let f = gauge.fraction(env.world());
            eprintln!("pouring on {robot}, seed {seed}: {} steps, {:.0}% of the water in the bowl", env.steps(), 100.0 * f);
            assert!(info.phase.success, "{robot} seed {seed}: no success in {} steps", env.steps());
            assert!(f >= pouring::SUCCESS_FRACTION);
        }
    }
}

/// Moves every cloth vertex with `f` (rest position -> new position), by
/// setting its three slide joints.
fn shape_cloth(env: &mut Env, f: impl Fn([f64; 3]) -> [f64; 3]) {
    let w = env.world_mut();
    for i in 0..folding::GRID * folding::GRID {
        let b = w.body_id(&format!("cloth_{i}")).unwrap();
        let rest = w.model().body_pos()[b];
        let a = w.joint_qpos_addr(w.model().body_jntadr()[b] as usize);
        let p = f(rest);
        let q = w.data_mut().qpos_mut();
        for k in 0..3 {
            q[a + k] = p[k] - rest[k];
        }
    }
    w.forward();
}

#[test]
fn cloth_success_measure_tells_a_hand_folded_cloth_from_a_flat_one() {
    let mut env = Env::new("folding", RobotKind::Sphere).unwrap();
    env.reset_to(&init(&[("cloth", [0.38, 0.2, 0.0]), ("cloth_axis", [1.0, 0.0, 0.0])])).unwrap();
    let gauge = folding::ClothGauge::new(env.world()).unwrap();
    // Flat: the corners a diagonal apart, the full footprint.
    let d = gauge.corner_distance(env.world());
    assert!((d - 0.2 * 2f64.sqrt()).abs() < 1e-6, "flat corner distance {d}");
    assert!((gauge.footprint(env.world()) - 1.0).abs() < 1e-9);
    assert!(!gauge.folded(env.world()) && !env.phase().success);
    // Folded by hand along the diagonal through the other two corners: every
    // vertex on cloth_0's side is mirrored across it (and lifted a little).
    let (c0, c48) = ([0.28, 0.1], [0.48, 0.3]);
    let mid = [(c0[0] + c48[0]) / 2.0, (c0[1] + c48[1]) / 2.0];
    let fold = |p: [f64; 3]| {
        // The fold line runs through `mid` along (1, -1): side = (p - mid) . (1, 1).
        let s = (p[0] - mid[0]) + (p[1] - mid[1]);
        if s < 0.0 { [p[0] - s, p[1] - s, p[2] + 0.004] } else { p }
    };
    shape_cloth(&mut env, fold);
    let d = gauge.corner_distance(env.world());
    assert!(d < 1e-9, "folded corners {d} apart");
    let fp = gauge.footprint(env.world());
    assert!((fp - 0.5).abs() < 1e-6, "a diagonal fold halves the footprint, got {fp}");
    assert!(gauge.folded(env.world()));
    assert!(env.phase().success, "folded, nothing grasped");
    // The corner on top of the other but the cloth bunched up elsewhere is
    // not enough on its own: a corner brought over with the footprint kept.
    shape_cloth(&mut env, |p| p);
    shape_cloth(&mut env, |p| if (p[0] - 0.28).abs() < 1e-6 && (p[1] - 0.1).abs() < 1e-6 { [0.46, 0.29, 0.01] } else { p });
    assert!(gauge.corner_distance(env.world()) < 0.04);
    assert!(gauge.footprint(env.world()) > 0.9, "one vertex moved inside the hull keeps most of it");
    assert!(!gauge.folded(env.world()));
}

#[test]
fn hull_area_of_known_shapes() {
    let square = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5], [0.2, 0.7]];
    assert!((folding::hull_area(&square) - 1.0).abs() < 1e-12);
    assert!((folding::hull_area(&[[0.0, 0.0], [2.0, 0.0], [0.0, 1.0]]) - 1.0).abs() < 1e-12);
    assert_eq!(folding::hull_area(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]), 0.0);
}

/// Sets the peg's pose: centre and a turn about world x (radians).
fn place_peg(env: &mut Env, c: [f64; 3], roll: f64) {
    let w = env.world_mut();
    let a = w.joint_qpos_addr(w.joint_id("peg_free").unwrap());
    let q = w.data_mut().qpos_mut();
    q[a..a + 3].copy_from_slice(&c);
    q[a + 3..a + 7].copy_from_slice(&[(roll / 2.0).cos(), (roll / 2.0).sin(), 0.0, 0.0]);
    w.forward();
}

#[test]
fn peg_tilt_is_measured_from_the_vertical_on_hand_set_poses() {
    let mut env = Env::new("pivoting", RobotKind::Ur5).unwrap();
    env.reset(0).unwrap();
    let gauge = genflow::tasks::pivoting::PegGauge::new(env.world()).unwrap();
    let lying = gauge.tilt(env.world());
    assert!((lying - std::f64::consts::FRAC_PI_2).abs() < 1e-6, "a lying peg is pi/2 from vertical, got {lying}");
    for deg in [0.0_f64, 5.0, 9.5, 30.0, 60.0, 90.0, 180.0] {
        // Turned about x from lying along y: 90 degrees stands it up, so
        // its tilt from vertical is |90 - deg| folded into [0, 90].
        place_peg(&mut env, [0.5, 0.1, 0.08], deg.to_radians());
        let want = (90.0 - deg).abs().min(180.0 - (90.0 - deg).abs()).to_radians();
        let got = gauge.tilt(env.world());
        assert!((got - want).abs() < 1e-9, "turned {deg} deg: tilt {got}, expected {want}");
        assert_eq!(gauge.upright(env.world()), want <= 10f64.to_radians() + 1e-12, "turned {deg} deg");
    }
    // Standing must hold for 5 control steps: the first upright reading is not success.
    place_peg(&mut env, [0.5, 0.1, 0.07], std::f64::consts::FRAC_PI_2);
    assert!(!env.phase().success, "upright for an instant is not yet standing");
}

#[test]
fn the_pivoting_expert_stands_the_peg_against_the_wall_without_grasping_it() {
    // As `genflow envs check` runs it: a seeded reset, the expert with the
    // collection noise, until the episode ends.
    let mut env = Env::new("pivoting", RobotKind::Ur5).unwrap();
    let gauge = genflow::tasks::pivoting::PegGauge::new(env.world()).unwrap();
    let seed = 0;
    let start = env.reset(seed).unwrap();
    assert!(!start.subgoal && !start.success, "nothing touches the lying peg at the start");
    let mut expert = env.expert(ExpertNoise::COLLECT, seed);
    let mut touched = 0;
    let info = loop {
        let a = env.expert_action(expert.as_mut());
        let info = env.step(&a).unwrap();
        touched += info.phase.subgoal as usize;
        if info.done {
            break info;
        }
    };
    let tilt = gauge.tilt(env.world()).to_degrees();
    eprintln!("pivoting on ur5, seed {seed}: {} steps, {touched} of them in contact, tilt {tilt:.1} deg", env.steps());
    assert!(info.phase.success, "seed {seed}: no success in {} steps (tilt {tilt:.1} deg)", env.steps());
    assert!(tilt <= 10.0, "standing means within 10 degrees of vertical, got {tilt}");
    assert!(touched >= 5, "the contact sub-goal holds while the fingers push the peg ({touched} steps)");
    assert!(!info.phase.subgoal, "the fingers have let go of the standing peg");
}
