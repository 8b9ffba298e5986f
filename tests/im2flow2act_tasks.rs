//! The Im2Flow2Act tasks beyond pick-n-place (opening, pouring, folding)
//! and pivoting, against real MuJoCo: each task's success measure on
//! hand-set states.

use genflow::env::Env;
use genflow::robots::RobotKind;
use genflow::tasks::{opening, Init};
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
