//! The simulation core against real MuJoCo: loading, rendering, the camera
//! model and deterministic stepping.

use genflow::sim::{Camera, Renderer, SimError, World};
use genflow::tasks::asset;

fn scene() -> World {
    World::from_file(asset("scenes/pick_n_place_sphere.xml")).expect("scene loads")
}

fn place_marker(world: &mut World, p: [f64; 3]) {
    let body = world.body_id("marker").unwrap();
    let mocap = world.model().body_mocapid()[body] as usize;
    world.data_mut().mocap_pos_mut()[mocap] = p;
    world.forward();
}

#[test]
fn marker_projects_onto_its_segmentation_centroid() {
    let mut world = scene();
    let cam = world.camera_id("front").unwrap();
    let marker = world.body_id("marker").unwrap();
    let size = 256;
    let mut r = Renderer::new(&world, size, size).unwrap();
    r.set_geom_group(5, true);
    let points = [[0.55, 0.0, 0.1], [0.45, -0.2, 0.05], [0.7, 0.15, 0.2], [0.4, 0.1, 0.3], [0.75, -0.1, 0.05]];
    for p in points {
        place_marker(&mut world, p);
        let seg = r.segment(&mut world, cam).unwrap();
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
        for y in 0..size {
            for x in 0..size {
                if seg.body_at(x, y) == marker as i32 {
                    sx += x as f64 + 0.5;
                    sy += y as f64 + 0.5;
                    n += 1;
                }
            }
        }
        assert!(n > 10, "marker at {p:?} covers only {n} pixels");
        let camera = Camera::of(&world, cam, size, size);
        let [u, v, _] = camera.project(p).unwrap();
        let (cx, cy) = (sx / n as f64, sy / n as f64);
        let err = ((u - cx).powi(2) + (v - cy).powi(2)).sqrt();
        assert!(err < 1.0, "marker at {p:?}: projected ({u:.2}, {v:.2}), segmentation centroid ({cx:.2}, {cy:.2}), {err:.2} px apart");
    }
}

#[test]
fn segmentation_ids_are_real_geoms_and_bodies() {
    let mut world = scene();
    let cam = world.camera_id("front").unwrap();
    let mut r = Renderer::new(&world, 128, 128).unwrap();
    let seg = r.segment(&mut world, cam).unwrap();
    let ngeom = world.model().ffi().ngeom as i32;
    let mug = world.body_id("mug").unwrap() as i32;
    let table = world.body_id("table").unwrap() as i32;
    assert!(seg.geom.iter().all(|&g| g >= -1 && g < ngeom));
    for (g, b) in seg.geom.iter().zip(&seg.body) {
        if *g >= 0 {
            assert_eq!(*b, world.geom_body(*g as usize) as i32);
        }
    }
    assert!(seg.body.contains(&mug), "the mug is in view");
    assert!(seg.body.contains(&table), "the table is in view");
}

/// The scene after its first actuator has moved for 200 steps, its front
/// camera, and a 96 x 80 renderer.
fn moved_scene_96x80() -> (World, usize, Renderer) {
    let mut world = scene();
    world.data_mut().ctrl_mut()[0] = 0.6;
    world.step(200).unwrap();
    let cam = world.camera_id("front").unwrap();
    let r = Renderer::new(&world, 96, 80).unwrap();
    (world, cam, r)
}

#[test]
fn two_renders_of_one_state_are_identical() {
    let (mut world, cam, mut r) = moved_scene_96x80();
    let a = r.render(&mut world, cam, true).unwrap();
    let b = r.render(&mut world, cam, true).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.rgb.len(), 96 * 80 * 3);
    assert_eq!(r.segment(&mut world, cam).unwrap(), r.segment(&mut world, cam).unwrap());
    // Not a blank image.
    let distinct: std::collections::HashSet<_> = a.rgb.chunks(3).collect();
    assert!(distinct.len() > 50);
}

/// `bench sim`'s frame profile times the frame `render` draws, not another
/// one: the same pixels, every stage timed, the draw the largest part; and
/// the shadows turned off change the picture and come back when turned on.
#[test]
fn a_profiled_frame_is_the_rendered_frame() {
    let (mut world, cam, mut r) = moved_scene_96x80();
    let plain = r.render(&mut world, cam, false).unwrap();
    let (profiled, p) = r.profile(&mut world, cam).unwrap();
    assert_eq!(profiled, plain);
    assert!(p.scene_update > 0.0 && p.draw > 0.0 && p.read_back > 0.0 && p.convert >= 0.0, "{p:?}");
    assert!(p.draw > p.scene_update && p.draw > p.read_back, "{p:?}");
    assert!((p.total() - (p.scene_update + p.draw + p.read_back + p.convert)).abs() < 1e-12);
    r.set_shadows(false);
    let (unshadowed, _) = r.profile(&mut world, cam).unwrap();
    assert_ne!(unshadowed.rgb, plain.rgb, "the scene's light casts a shadow");
    r.set_shadows(true);
    assert_eq!(r.render(&mut world, cam, false).unwrap(), plain, "shadows come back");
}

#[test]
fn depth_is_metric_and_rows_start_at_the_top() {
    let mut world = scene();
    let cam = world.camera_id("front").unwrap();
    let size = 128;
    let mut r = Renderer::new(&world, size, size).unwrap();
    r.set_geom_group(5, true);
    let p = [0.6, 0.0, 0.15];
    place_marker(&mut world, p);
    let frame = r.render(&mut world, cam, true).unwrap();
    let camera = Camera::of(&world, cam, size, size);
    let [u, v, z] = camera.project(p).unwrap();
    let d = frame.depth_at(u as usize, v as usize).unwrap() as f64;
    // The marker's front surface is one radius (0.012 m) nearer than its centre, at most.
    assert!(z - d > 0.0 && z - d < 0.0125, "centre depth {z:.4}, rendered {d:.4}");
    // The top rows show the far background, the bottom rows the near table.
    let top = frame.depth_at(size / 2, 0).unwrap();
    let bottom = frame.depth_at(size / 2, size - 1).unwrap();
    assert!(top > bottom, "top row depth {top} should exceed bottom row depth {bottom}");
    // Unprojecting the rendered depth lands on the marker's surface.
    let q = camera.unproject(u, v, d);
    let off = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2)).sqrt();
    assert!(off < 0.0125 + 1e-3, "unprojected point is {off:.4} m from the marker centre");
}

#[test]
fn visibility_by_depth_test() {
    let mut world = scene();
    let cam = world.camera_id("front").unwrap();
    let size = 128;
    let mut r = Renderer::new(&world, size, size).unwrap();
    let frame = r.render(&mut world, cam, true).unwrap();
    let camera = Camera::of(&world, cam, size, size);
    let mug = world.body_pos(world.body_id("mug").unwrap());
    // The mug's front face is visible; a point inside the mug, behind its front face, is not.
    let front = [mug[0] + 0.033, mug[1], mug[2]];
    let behind = [mug[0] - 0.02, mug[1], mug[2]];
    assert!(camera.is_visible(front, &frame, 0.005));
    assert!(!camera.is_visible(behind, &frame, 0.005));
    // Out of the image is not visible.
    assert!(!camera.is_visible([0.6, 3.0, 0.0], &frame, 0.005));
}

#[test]
fn stepping_is_deterministic_and_state_restores() {
    let mut world = scene();
    world.data_mut().ctrl_mut().copy_from_slice(&[0.55, -0.04, 0.05]);
    world.step(300).unwrap();
    let saved = world.save_state();
    let run = |w: &mut World| {
        w.data_mut().ctrl_mut()[1] = 0.1;
        w.step(250).unwrap();
        w.data().qpos().to_vec()
    };
    let first = run(&mut world);
    world.restore_state(&saved).unwrap();
    assert_eq!(world.save_state(), saved);
    let second = run(&mut world);
    assert_eq!(first, second, "replay from a restored state is bit-identical");

    let mut other = scene();
    other.data_mut().ctrl_mut().copy_from_slice(&[0.55, -0.04, 0.05]);
    other.step(300).unwrap();
    assert_eq!(other.save_state(), saved, "a fresh world replays the same way");
}

#[test]
fn loading_errors_name_the_file_and_mujocos_message() {
    let dir = std::env::temp_dir().join(format!("genflow-bad-mjcf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.xml");
    std::fs::write(&bad, "<mujoco><worldbody><geom type=\"sphere\" size=\"-1\"/><bogus/></worldbody></mujoco>").unwrap();
    let Err(err) = World::from_file(&bad) else { panic!("bad MJCF loaded") };
    let msg = err.to_string();
    assert!(msg.contains("bad.xml"), "{msg}");
    assert!(matches!(err, SimError::Load { .. }));
    assert!(msg.to_lowercase().contains("bogus") || msg.to_lowercase().contains("schema") || msg.contains("size"), "MuJoCo's message is kept: {msg}");

    let Err(missing) = World::from_file(dir.join("nope.xml")) else { panic!("a missing file loaded") };
    assert!(matches!(missing, SimError::MissingFile(_)), "{missing}");
    assert!(missing.to_string().contains("nope.xml"));

    let Err(from_string) = World::from_xml_string("<mujoco><worldbody><body><joint type=\"ball\" range=\"0 1 2\"/></body></worldbody>", "inline") else { panic!() };
    assert!(from_string.to_string().contains("inline"), "{from_string}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn includes_resolve_relative_to_the_file() {
    let dir = std::env::temp_dir().join(format!("genflow-include-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("parts")).unwrap();
    std::fs::write(dir.join("parts/ball.xml"), "<mujoco><worldbody><body name=\"ball\"><freejoint/><geom size=\"0.1\"/></body></worldbody></mujoco>").unwrap();
    std::fs::write(dir.join("main.xml"), "<mujoco><include file=\"parts/ball.xml\"/></mujoco>").unwrap();
    let world = World::from_file(dir.join("main.xml")).unwrap();
    assert!(world.body_id("ball").is_ok());
    let Err(e) = world.body_id("nope") else { panic!() };
    assert!(e.to_string().contains("nope"));
    std::fs::remove_dir_all(&dir).ok();
}

/// `RenderQuality`: the default draws the model's own pictures, byte for
/// byte; a smaller shadow map without multisampling changes them only a
/// little (the figure is in docs/results/rendering.md), and the world's
/// model keeps its own settings.
#[test]
fn render_quality_defaults_to_the_authored_pictures_and_stays_close_when_lowered() {
    use genflow::env::Env;
    use genflow::robots::RobotKind;
    use genflow::sim::RenderQuality;
    let mut env = Env::new("assembly", RobotKind::Sawyer).unwrap();
    env.reset(3).unwrap();
    let authored = env.render(&mut env.renderer(128).unwrap(), false).unwrap();
    let default = env.render(&mut env.renderer_with(128, RenderQuality::default()).unwrap(), false).unwrap();
    assert_eq!(authored.rgb, default.rgb, "the default quality is the model's own");
    let fast = RenderQuality { shadow_size: Some(1024), samples: Some(0), reflections: false };
    let lowered = env.render(&mut env.renderer_with(128, fast).unwrap(), false).unwrap();
    let diff: Vec<f64> = authored.rgb.iter().zip(&lowered.rgb).map(|(&a, &b)| (a as f64 - b as f64).abs()).collect();
    let mean = diff.iter().sum::<f64>() / diff.len() as f64;
    let changed = diff.iter().filter(|&&d| d > 16.0).count() as f64 / diff.len() as f64;
    eprintln!("assembly 128 px, shadow 1024 / no multisampling / no reflections: mean |diff| {mean:.2} levels, {:.1}% of values off by more than 16", 100.0 * changed);
    assert!(mean > 0.0, "the lowered settings took effect");
    assert!(mean < 4.0 && changed < 0.05, "mean |diff| {mean:.2}, {:.1}% changed by > 16", 100.0 * changed);
    assert_eq!(env.world().model().ffi().vis.quality.shadowsize, 4096, "the world's model keeps its shadow map");
    // Out-of-range values are refused by key.
    assert!(RenderQuality { shadow_size: Some(0), ..fast }.validate("collect.render").unwrap_err().contains("collect.render.shadow_size"));
}
