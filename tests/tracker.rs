//! The learned tracker through the binary, on a tiny real dataset and net:
//! `train-tracker` (same seed, same weights; a killed run resumes),
//! `eval tracker`, `track` on a GIF, `collect --tracker learned`, and the
//! errors bad input gets.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{csv_without, fails, ok, same_file, tensors};




/// The quickstart config shrunk: 64 px, an 8 x 8 grid, 5 sphere episodes, a tiny tracker.
fn tiny_config(dir: &Path, steps: usize, name: &str) -> PathBuf {
    let q = genflow::config::QUICKSTART;
    let start = q.find("\ntracker:\n").unwrap() + 1;
    let end = q.find("\npipeline:\n").unwrap() + 1;
    let tracker = format!(
        "tracker:
  model: {{channels: 8, levels: 2, radius: 2, dim: 16, heads: 2, blocks: 1, virtual_tracks: 4, iterations: 2, window: 4, stride: 2}}
  steps: {steps}
  lr: 1.0e-3
  weight_decay: 0.0
  batch: 2
  points: 8
  object_share: 0.75
  max_frame_step: 2
  gamma: 0.8
  occluded_weight: 0.2
  visibility_weight: 1.0
  augment: {{brightness: 0.1, contrast: 0.1, colour: 0.1, noise: 0.01}}
  holdout_every: 5
  val_every: 2
  checkpoint_every: 2
"
    );
    let text = format!("{}{}{}", &q[..start], tracker, &q[end..])
        .replace("episodes_per_task: 50", "episodes_per_task: 5")
        .replace("size: 128                # square", "size: 64                # square")
        .replace("grid_h: 32", "grid_h: 8")
        .replace("grid_w: 32", "grid_w: 8")
        .replace("t: 32 ", "t: 8 ")
        .replace("robots: []", "robots: [sphere]")
        .replace("image_size: 128 ", "image_size: 64 ")
        .replace("eval_episodes: 10\n", "eval_episodes: 1\n")
        // Two expert episodes in the replay (the quickstart's 50 would be most of the test's time).
        .replace("demo_episodes: 50 ", "demo_episodes: 2 ");
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// A SafeTensors file's tensors by name (the header's key order is not fixed).
fn wait_for_step(state: &Path, at_least: u64, child: &mut std::process::Child) {
    let t0 = Instant::now();
    loop {
        if let Ok(text) = std::fs::read_to_string(state) {
            let v: serde_json::Value = serde_json::from_str(&text).unwrap();
            if v["step"].as_u64().unwrap() >= at_least {
                return;
            }
        }
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it could be killed");
        assert!(t0.elapsed() < Duration::from_secs(300), "no checkpoint within 5 minutes");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn train_evaluate_track_and_collect_with_a_tiny_tracker() {
    let dir = std::env::temp_dir().join(format!("genflow-tracker-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = tiny_config(&dir, 6, "tiny.yaml");
    let c = cfg.to_str().unwrap();
    let data = dir.join("data");
    let d = data.to_str().unwrap();
    ok(&["collect", "--config", c, "--out", d]);

    // Two runs from the same seed end with the same weights.
    let (a, b) = (dir.join("a"), dir.join("b"));
    let out = ok(&["train-tracker", "--config", c, "--dataset", d, "--out", a.to_str().unwrap(), "--json"]);
    let s: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(s["steps"], 6);
    assert!(s["val_epe_px"].as_f64().unwrap().is_finite());
    for f in ["tracker.safetensors", "config.json", "state.json", "metrics.csv", "loss.png"] {
        assert!(a.join(f).is_file(), "{f} missing");
    }
    let csv = std::fs::read_to_string(a.join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 3, "a row every 2 steps:\n{csv}");
    ok(&["train-tracker", "--config", c, "--dataset", d, "--out", b.to_str().unwrap(), "--json"]);
    assert!(tensors(&a.join("tracker.safetensors")) == tensors(&b.join("tracker.safetensors")), "same seed, same weights");
    // ... written to the same bytes (sorted headers, moments in name order).
    same_file(&a, &b, "tracker.safetensors");
    same_file(&a, &b, "optimizer.bpk");

    // A run killed after its first checkpoint resumes and finishes.
    let long = tiny_config(&dir, 40, "long.yaml");
    let k = dir.join("killed");
    let args = ["train-tracker", "--config", long.to_str().unwrap(), "--dataset", d, "--out", k.to_str().unwrap(), "--json"];
    let mut child = Command::new(env!("CARGO_BIN_EXE_genflow")).args(args).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    wait_for_step(&k.join("state.json"), 2, &mut child);
    child.kill().unwrap();
    child.wait().unwrap();
    let resumed_from: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(k.join("state.json")).unwrap()).unwrap();
    assert!(resumed_from["step"].as_u64().unwrap() < 40, "killed before the end");
    let out = ok(&args);
    let s: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(s["steps"], 40);
    // It ends as the uninterrupted run does: the same weights, AdamW moments
    // and metric rows (the moments travel with the checkpoint).
    let straight = dir.join("straight");
    ok(&["train-tracker", "--config", long.to_str().unwrap(), "--dataset", d, "--out", straight.to_str().unwrap(), "--json"]);
    same_file(&straight, &k, "tracker.safetensors");
    same_file(&straight, &k, "optimizer.bpk");
    assert_eq!(csv_without(&straight.join("metrics.csv"), "steps_per_s"), csv_without(&k.join("metrics.csv"), "steps_per_s"));
    // Another config into the same folder is refused, and the weights stay.
    let before = std::fs::read(k.join("tracker.safetensors")).unwrap();
    let err = fails(&["train-tracker", "--config", c, "--dataset", d, "--out", k.to_str().unwrap()]);
    assert!(err.contains("another config"), "{err}");
    assert!(std::fs::read(k.join("tracker.safetensors")).unwrap() == before, "the refused run left the weights as they were");

    // eval tracker: TAP-Vid metrics on the held-out episode, beside zero motion.
    let out = ok(&["eval", "tracker", "--checkpoint", a.to_str().unwrap(), "--dataset", d, "--json"]);
    let e: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(e["episodes_used"], "held-out");
    assert_eq!(e["episodes"], 1);
    for m in ["learned", "zero_motion"] {
        for key in ["delta_avg", "occlusion_accuracy", "average_jaccard"] {
            let v = e[m][key].as_f64().unwrap();
            assert!((0.0..=100.0).contains(&v), "{m}.{key} = {v}");
        }
        assert!(e[m]["pairs"].as_u64().unwrap() > 0);
    }
    // One task: its row is the whole evaluation.
    assert_eq!(e["per_task"].as_array().unwrap().len(), 1);
    assert_eq!(e["per_task"][0]["task"], "pick-n-place");
    assert_eq!(e["per_task"][0]["episodes"], 1);
    assert_eq!(e["per_task"][0]["learned"], e["learned"]);
    assert_eq!(e["per_task"][0]["zero_motion"], e["zero_motion"]);
    let online = ok(&["eval", "tracker", "--checkpoint", a.to_str().unwrap(), "--dataset", d, "--online", "--frame-step", "2", "--json"]);
    assert!(online.contains("\"online\":true"), "{online}");

    // bench tracker: inference rows and a training step taken apart.
    let out = ok(&["bench", "tracker", "--config", c, "--frames", "12", "--train-steps", "1", "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["inference"].as_array().unwrap().len(), 6, "{out}");
    assert!(v["train"]["steps_per_s"].as_f64().unwrap() > 0.0, "{out}");
    for part in ["clips", "batch", "encoder", "window", "loss", "backward", "optimiser"] {
        assert!(v["train"]["parts"][part].as_f64().unwrap() > 0.0, "{part} in {out}");
    }

    // track: a GIF of a dataset episode's frames, queries from a CSV.
    let gif = dir.join("frames.gif");
    ok(&["render", "--dataset", d, "--episode", "0", "--out", gif.to_str().unwrap()]);
    let queries = dir.join("q.csv");
    std::fs::write(&queries, "frame,x,y\n0,30.5,33\n0,20,40\n2,31,31\n").unwrap();
    let tracks = dir.join("tracks.csv");
    let args = ["track", "--checkpoint", a.to_str().unwrap(), "--video", gif.to_str().unwrap(), "--queries", queries.to_str().unwrap()];
    let out = ok(&[&args[..], &["--out", tracks.to_str().unwrap(), "--json"]].concat());
    let s: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let frames = s["frames"].as_u64().unwrap() as usize;
    assert!(frames > 5);
    let text = std::fs::read_to_string(&tracks).unwrap();
    assert_eq!(text.lines().count(), 1 + 3 * frames, "one row per point and frame");
    assert!(text.starts_with("point,frame,x,y,visible\n"));
    // The third query is held where it was given until its frame.
    assert!(text.contains("\n2,0,31.000,31.000,0\n"), "{}", &text[..200.min(text.len())]);
    let drawn = dir.join("tracks.gif");
    ok(&[&args[..], &["--out", drawn.to_str().unwrap(), "--online"]].concat());
    assert!(std::fs::metadata(&drawn).unwrap().len() > 1000);

    // collect --tracker learned: the flow comes from the learned tracker.
    let learned = dir.join("learned-data");
    let small = std::fs::read_to_string(&cfg).unwrap().replace("episodes_per_task: 5", "episodes_per_task: 1");
    let one = dir.join("one.yaml");
    std::fs::write(&one, small).unwrap();
    ok(&["collect", "--config", one.to_str().unwrap(), "--out", learned.to_str().unwrap(), "--tracker", "learned", "--tracker-checkpoint", a.to_str().unwrap(), "--keep", "all"]);
    assert!(learned.join("manifest.json").is_file());

    // train-rl --tracker learned: the tracker follows the object's points every agent step.
    let rl = dir.join("rl");
    let out = ok(&["train-rl", "--config", c, "--robot", "sphere", "--reward", "sparse", "--obs", "state", "--frames", "120", "--tracker", "learned", "--tracker-checkpoint", a.to_str().unwrap(), "--out", rl.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert!(v["frames"].as_u64().unwrap() >= 120 && v["episodes"].as_u64().unwrap() >= 1, "{out}");
    let err = fails(&["train-rl", "--config", c, "--robot", "sphere", "--reward", "sparse", "--obs", "state", "--frames", "120", "--tracker", "learned", "--out", dir.join("rl2").to_str().unwrap()]);
    assert!(err.contains("tracker_checkpoint"), "{err}");

    // Appearance randomisation changes the pictures, not the physics or the tracks.
    let varied = dir.join("varied");
    let text = std::fs::read_to_string(&one).unwrap().replace("appearance: {colour: 0.0, light: 0.0, camera: 0.0}", "appearance: {colour: 0.3, light: 0.3, camera: 0.0}");
    let vy = dir.join("varied.yaml");
    std::fs::write(&vy, text).unwrap();
    ok(&["collect", "--config", vy.to_str().unwrap(), "--out", varied.to_str().unwrap(), "--keep", "all"]);
    let plain = genflow::data::EpisodeArrays::load(&data.join("episodes/pick-n-place_sphere_00000.npz")).unwrap();
    let other = genflow::data::EpisodeArrays::load(&varied.join("episodes/pick-n-place_sphere_00000.npz")).unwrap();
    assert_ne!(plain.first_frame, other.first_frame, "the colours changed");
    assert_eq!(plain.tracks, other.tracks, "the same oracle tracks");
    assert_eq!(plain.actions, other.actions, "the same rollout");
    std::fs::write(&vy, std::fs::read_to_string(&one).unwrap().replace("appearance: {colour: 0.0, light: 0.0, camera: 0.0}", "appearance: {colour: 1.5, light: 0.0, camera: 0.0}")).unwrap();
    let err = fails(&["collect", "--config", vy.to_str().unwrap(), "--out", dir.join("v2").to_str().unwrap()]);
    assert!(err.contains("collect.appearance.colour"), "{err}");
    // A moved camera moves the pictures and the projected tracks, not the rollout.
    let moved = dir.join("moved");
    std::fs::write(&vy, std::fs::read_to_string(&one).unwrap().replace("appearance: {colour: 0.0, light: 0.0, camera: 0.0}", "appearance: {colour: 0.0, light: 0.0, camera: 0.02}")).unwrap();
    ok(&["collect", "--config", vy.to_str().unwrap(), "--out", moved.to_str().unwrap(), "--keep", "all"]);
    let m = genflow::data::EpisodeArrays::load(&moved.join("episodes/pick-n-place_sphere_00000.npz")).unwrap();
    assert_eq!(plain.actions, m.actions, "the same rollout");
    assert_ne!(plain.extrinsics, m.extrinsics, "the camera moved");
    assert_ne!(plain.tracks, m.tracks, "and the oracle projects through it");

    // Bad input: clear errors that name the file or the key.
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "0,12\n").unwrap();
    let err = fails(&["track", "--checkpoint", a.to_str().unwrap(), "--video", gif.to_str().unwrap(), "--queries", bad.to_str().unwrap()]);
    assert!(err.contains("bad.csv line 1") && err.contains("frame,x,y"), "{err}");
    std::fs::write(&bad, "0,999,3\n").unwrap();
    let err = fails(&["track", "--checkpoint", a.to_str().unwrap(), "--video", gif.to_str().unwrap(), "--queries", bad.to_str().unwrap()]);
    assert!(err.contains("outside"), "{err}");
    let err = fails(&["track", "--checkpoint", d, "--video", gif.to_str().unwrap(), "--queries", queries.to_str().unwrap()]);
    assert!(err.contains("not a train-tracker run"), "{err}");
    let err = fails(&["collect", "--config", one.to_str().unwrap(), "--out", dir.join("x").to_str().unwrap(), "--tracker", "learned"]);
    assert!(err.contains("--tracker-checkpoint"), "{err}");
    let no_tracks = dir.join("no-tracks");
    let text = std::fs::read_to_string(&one).unwrap().replace("store_tracks: true", "store_tracks: false");
    let nt = dir.join("nt.yaml");
    std::fs::write(&nt, text).unwrap();
    ok(&["collect", "--config", nt.to_str().unwrap(), "--out", no_tracks.to_str().unwrap()]);
    let err = fails(&["train-tracker", "--config", c, "--dataset", no_tracks.to_str().unwrap(), "--out", dir.join("y").to_str().unwrap()]);
    assert!(err.contains("store_tracks"), "{err}");
    let broken = std::fs::read_to_string(&cfg).unwrap().replace("window: 4, stride: 2", "window: 4, stride: 4");
    let bad_yaml = dir.join("bad.yaml");
    std::fs::write(&bad_yaml, broken).unwrap();
    let err = fails(&["train-tracker", "--config", bad_yaml.to_str().unwrap(), "--dataset", d, "--out", dir.join("z").to_str().unwrap()]);
    assert!(err.contains("tracker.model") && err.contains("stride"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
