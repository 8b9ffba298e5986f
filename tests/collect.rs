//! `genflow collect` against real MuJoCo and real files: oracle tracks
//! against true object poses, visibility, the filters, resuming after a
//! kill, and worker-independent bytes.

use genflow::data::{Dataset, EpisodeArrays, Manifest};
use genflow::sim::{Camera, Renderer, World};
use genflow::tasks::asset;
use genflow::tracker::{Observation, OracleTracker, PointTracker};
use nalgebra::{Matrix3, Matrix4, UnitQuaternion, Vector3, Vector4};
use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::{scratch};


/// A tiny collect config: small images, a coarse grid, few flow frames.
fn tiny_config(dir: &Path, robots: &str, episodes: usize) -> PathBuf {
    let text = genflow::config::QUICKSTART
        .replace("episodes_per_task: 50", &format!("episodes_per_task: {episodes}"))
        .replace("size: 128                # square", "size: 64                # square")
        .replace("t: 32 ", "t: 8 ")
        .replace("grid_h: 32", "grid_h: 12")
        .replace("grid_w: 32", "grid_w: 12")
        .replace("robots: []", &format!("robots: [{robots}]"));
    let path = dir.join("tiny.yaml");
    std::fs::write(&path, text).unwrap();
    path
}

fn collect(cfg: &Path, out: &Path, workers: usize) {
    let st = Command::new(env!("CARGO_BIN_EXE_genflow"))
        .args(["collect", "--config", cfg.to_str().unwrap(), "--out", out.to_str().unwrap(), "--workers", &workers.to_string()])
        .status()
        .unwrap();
    assert!(st.success());
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir.join("episodes"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap()))
        .collect();
    v.sort();
    v
}

#[test]
fn one_and_two_workers_write_identical_files() {
    let dir = scratch("workers");
    let cfg = tiny_config(&dir, "sphere, ur5", 2);
    let (a, b) = (dir.join("w1"), dir.join("w2"));
    collect(&cfg, &a, 1);
    collect(&cfg, &b, 2);
    let (fa, fb) = (files(&a), files(&b));
    assert_eq!(fa.len(), 8, "4 episodes, each an .npz and a record");
    assert!(fa == fb, "episode files differ between 1 and 2 workers");
    let (ma, mb) = (Manifest::load(&a).unwrap(), Manifest::load(&b).unwrap());
    assert_eq!(ma.episodes, mb.episodes);
    let manifest = |d: &Path| std::fs::read(d.join("manifest.json")).unwrap();
    assert!(manifest(&a) == manifest(&b), "the manifest depends on the worker count");

    // Two shards (each a job of an array), merged: the same dataset as one run.
    let run = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_genflow")).args(args).output().unwrap();
        (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let c = cfg.to_str().unwrap();
    let (s0, s1, merged) = (dir.join("s0"), dir.join("s1"), dir.join("merged"));
    for (shard, out) in [("0/2", &s0), ("1/2", &s1)] {
        let (ok, err) = run(&["collect", "--config", c, "--shard", shard, "--out", out.to_str().unwrap()]);
        assert!(ok, "{err}");
    }
    assert_eq!(files(&s0).len() + files(&s1).len(), fa.len(), "the shards split the plan");
    let (ok, err) = run(&["data", "merge", s0.to_str().unwrap(), "--out", merged.to_str().unwrap()]);
    assert!(!ok && err.contains("shard 1/2 is missing"), "{err}");
    let (ok, err) = run(&["data", "merge", s0.to_str().unwrap(), s1.to_str().unwrap(), "--out", merged.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert!(files(&merged) == fa, "merged episodes differ from one run's");
    assert!(manifest(&merged) == manifest(&a), "the merged manifest differs from one run's");
    assert!(std::fs::read(merged.join("config.json")).unwrap() == std::fs::read(a.join("config.json")).unwrap());
    let (ok, err) = run(&["collect", "--config", c, "--shard", "2/2", "--out", dir.join("bad").to_str().unwrap()]);
    assert!(!ok && err.contains("--shard 2/2") && !dir.join("bad").exists(), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_killed_run_resumes_to_the_same_files() {
    let dir = scratch("resume");
    let cfg = tiny_config(&dir, "sphere", 6);
    let whole = dir.join("whole");
    collect(&cfg, &whole, 1);

    let cut = dir.join("cut");
    let mut child = Command::new(env!("CARGO_BIN_EXE_genflow"))
        .args(["collect", "--config", cfg.to_str().unwrap(), "--out", cut.to_str().unwrap(), "--workers", "1"])
        .spawn()
        .unwrap();
    let first = cut.join("episodes/pick-n-place_sphere_00001.json");
    let t0 = std::time::Instant::now();
    while !first.exists() && t0.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!cut.join("manifest.json").exists() || files(&cut).len() < 12, "the run was cut short");
    let before = files(&cut).len();
    assert!(before < 12, "killed before the end ({before} files)");
    // Resumed with another number of workers: the same run (the episodes
    // are the same bytes whatever the count), so it is accepted.
    collect(&cfg, &cut, 2);
    assert!(files(&whole) == files(&cut), "the resumed dataset differs from an uninterrupted one");
    assert_eq!(Manifest::load(&whole).unwrap().episodes, Manifest::load(&cut).unwrap().episodes);

    // Another config into the same folder is refused, and nothing is touched.
    let other = dir.join("other.yaml");
    std::fs::write(&other, std::fs::read_to_string(&cfg).unwrap().replace("points: 128", "points: 64")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_genflow"))
        .args(["collect", "--config", other.to_str().unwrap(), "--out", cut.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("another config"));
    assert!(files(&whole) == files(&cut));

    // A folder of unrelated files is not collected into.
    let busy = dir.join("busy");
    std::fs::create_dir_all(&busy).unwrap();
    std::fs::write(busy.join("notes.txt"), "mine").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_genflow")).args(["collect", "--config", cfg.to_str().unwrap(), "--out", busy.to_str().unwrap()]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("notes.txt") && err.contains("not a collect run"), "{err}");
    assert_eq!(std::fs::read_dir(&busy).unwrap().count(), 1, "nothing written beside the unrelated file");
    std::fs::remove_dir_all(&dir).ok();
}

/// World -> pixel with the episode's own K and OpenCV extrinsics.
fn project(k: &[[f64; 3]; 3], e: &[[f64; 4]; 4], p: Vector3<f64>) -> (f64, f64) {
    let e = Matrix4::from_fn(|i, j| e[i][j]);
    let c = e * Vector4::new(p.x, p.y, p.z, 1.0);
    let k = Matrix3::from_fn(|i, j| k[i][j]);
    let q = k * Vector3::new(c.x / c.z, c.y / c.z, 1.0);
    (q.x, q.y)
}

#[test]
fn oracle_tracks_follow_the_true_object_pose_and_filters_split_mug_from_table() {
    let dir = scratch("oracle");
    let cfg = tiny_config(&dir, "ur5", 1);
    let out = dir.join("d");
    collect(&cfg, &out, 1);
    let ds = Dataset::open(&out).unwrap();
    assert_eq!(ds.len(), 1);
    let ep: EpisodeArrays = ds.episode(0).unwrap();
    let s = ep.size;
    let n = ep.points();
    let tracks = ep.tracks.as_ref().unwrap();
    let world = World::from_file(asset("scenes/pick_n_place_ur5.xml")).unwrap();
    let (mug, table) = (world.body_id("mug").unwrap() as i64, world.body_id("table").unwrap() as i64);
    let k = ep.intrinsics;
    let e = ep.extrinsics;
    let kinv = Matrix3::from_fn(|i, j| k[i][j]).try_inverse().unwrap();
    let em = Matrix4::from_fn(|i, j| e[i][j]).try_inverse().unwrap();
    let pose = |t: usize| {
        let o = &ep.object_poses[t * 7..t * 7 + 7];
        (Vector3::new(o[0], o[1], o[2]), UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(o[3], o[4], o[5], o[6])))
    };
    let (mut checked, mut worst) = (0, 0.0f64);
    let (mut mug_points, mut mug_moving, mut table_points, mut table_moving) = (0, 0, 0, 0);
    for p in 0..n {
        let (u, v) = (ep.keypoints[2 * p] as f64, ep.keypoints[2 * p + 1] as f64);
        let (x, y) = (u.floor() as usize, v.floor() as usize);
        let body = ep.first_segmentation[y * s + x];
        if body == table {
            table_points += 1;
            table_moving += ep.moving_mask[p] as usize;
        }
        if body != mug {
            continue;
        }
        mug_points += 1;
        mug_moving += ep.moving_mask[p] as usize;
        // Lift with the stored depth: along the view axis, OpenCV camera frame.
        let z = ep.first_depth[y * s + x] as f64;
        let ray = kinv * Vector3::new(u, v, 1.0);
        let cam = Vector4::new(ray.x * z, ray.y * z, z, 1.0);
        let w0 = em * cam;
        let (p0, q0) = pose(0);
        let local = q0.inverse() * (Vector3::new(w0.x, w0.y, w0.z) - p0);
        for t in 0..=ep.len() {
            let o = (t * n + p) * 3;
            if tracks[o + 2] < 0.5 {
                continue;
            }
            let (pt, qt) = pose(t);
            let (eu, ev) = project(&k, &e, pt + qt * local);
            let err = ((eu - tracks[o] as f64).powi(2) + (ev - tracks[o + 1] as f64).powi(2)).sqrt();
            worst = worst.max(err);
            checked += 1;
        }
    }
    assert!(checked > 100, "only {checked} visible mug points checked");
    assert!(worst < 0.5, "oracle tracks are {worst:.3} px from the mug's true pose");
    // The mug moved far: its points are all moving; the table's none.
    assert!(mug_points > 20 && mug_moving == mug_points, "{mug_moving}/{mug_points} mug points moving");
    assert!(table_points > 0 && table_moving == 0, "{table_moving}/{table_points} table points moving");
    assert!(ep.filtered_indices.len() >= 32);
    for &i in &ep.filtered_indices {
        assert!(ep.moving_mask[i as usize] && ep.segment_mask[i as usize]);
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_point_hidden_behind_another_body_is_invisible() {
    let mut world = World::from_file(asset("scenes/pick_n_place_sphere.xml")).unwrap();
    let cam_id = world.camera_id("overview").unwrap();
    let size = 128;
    let mut r = Renderer::new(&world, size, size).unwrap();
    let camera = Camera::of(&world, cam_id, size, size);
    // A table point where the mug is not yet.
    let spot = [0.6, 0.2, 0.0];
    let [u, v, _] = camera.project(spot).unwrap();
    let frame = r.render(&mut world, cam_id, true).unwrap();
    let seg = r.segment(&mut world, cam_id).unwrap();
    assert_eq!(seg.body_at(u as usize, v as usize), world.body_id("table").unwrap() as i32);
    let mut tracker = OracleTracker::new();
    let obs = Observation { frame: &frame, segmentation: Some(&seg), camera: &camera, world: &world };
    tracker.start(&obs, &[[u as f32, v as f32]]).unwrap();
    assert!(tracker.step(&obs).unwrap()[0].visible);
    // Stand the mug on that spot: the table point is now behind (under) it.
    let q = world.joint_qpos_addr(world.joint_id("mug_free").unwrap());
    world.data_mut().qpos_mut()[q..q + 3].copy_from_slice(&[0.6, 0.2, 0.045]);
    world.forward();
    let frame = r.render(&mut world, cam_id, true).unwrap();
    let obs = Observation { frame: &frame, segmentation: None, camera: &camera, world: &world };
    let tp = tracker.step(&obs).unwrap()[0];
    assert!(!tp.visible, "a table point under the mug is hidden");
    assert!((tp.u - u as f32).abs() < 1e-3 && (tp.v - v as f32).abs() < 1e-3, "the table point stays put");
}

#[test]
fn dataset_reader_names_missing_truncated_and_misshapen_files() {
    let dir = scratch("reader");
    let cfg = tiny_config(&dir, "sphere", 2);
    let out = dir.join("d");
    collect(&cfg, &out, 1);
    let ds = Dataset::open(&out).unwrap();
    assert_eq!(ds.len(), 2);
    let sample = ds.sample(0).unwrap();
    assert_eq!(sample.flow.shape(), [3, 8, 12, 12]);
    assert_eq!(sample.entry.text, "Put the red mug onto the green plate.");
    let batches = ds.batches(1, 7, &[0, 1]);
    assert_eq!(batches.len(), 2);
    assert_eq!(batches, ds.batches(1, 7, &[0, 1]), "seeded batches repeat");

    // Truncated: keep the first half of the bytes.
    let p0 = ds.path_of(0);
    let bytes = std::fs::read(&p0).unwrap();
    std::fs::write(&p0, &bytes[..bytes.len() / 2]).unwrap();
    let err = format!("{:#}", ds.episode(0).unwrap_err());
    assert!(err.contains(p0.file_name().unwrap().to_str().unwrap()), "{err}");

    // Misshapen: an episode whose flow has another shape than the manifest says.
    let p1 = ds.path_of(1);
    let mut ep = EpisodeArrays::load(&p1).unwrap();
    ep.flow = genflow::flow::Flow { t: 4, h: 12, w: 12, data: vec![0.0; 3 * 4 * 144] };
    ep.flow_frame_index.truncate(4);
    ep.save(&p1).unwrap();
    let err = format!("{:#}", ds.episode(1).unwrap_err());
    assert!(err.contains(p1.file_name().unwrap().to_str().unwrap()) && err.contains("manifest"), "{err}");

    // Missing.
    std::fs::remove_file(&p1).unwrap();
    let err = format!("{:#}", ds.episode(1).unwrap_err());
    assert!(err.contains(p1.file_name().unwrap().to_str().unwrap()) && err.contains("does not exist"), "{err}");
    let err = format!("{:#}", Dataset::open(dir.join("nowhere")).err().unwrap());
    assert!(err.contains("nowhere") && err.contains("manifest.json"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
