//! The `genflow` binary end to end: real files in, real files out, clear
//! errors and non-zero exits on bad input.

use genflow::io::{write_npy_f64, NpzReader};
use std::path::Path;

mod common;
use common::{fails, ok, scratch};





fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

#[test]
fn envs_list_names_every_task_and_robot() {
    let text = ok(&["envs", "list"]);
    assert!(text.contains("pick-n-place") && text.contains("sphere") && text.contains("ur5"));
    assert!(text.contains("Put the red mug onto the green plate."));
    let rows: serde_json::Value = serde_json::from_str(&ok(&["envs", "list", "--json"])).unwrap();
    assert!(rows.as_array().unwrap().len() >= 2);
}

#[test]
fn envs_check_reports_json_summary() {
    let out = ok(&["envs", "check", "--task", "pick-n-place", "--robot", "sphere", "--episodes", "3", "--seed", "4", "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    for key in ["task", "robot", "episodes", "success_rate", "mean_length", "env_steps_per_s", "physics_steps_per_s"] {
        assert!(v.get(key).is_some(), "missing {key} in {out}");
    }
    assert_eq!(v["episodes"], 3);
    assert!(v["success_rate"].as_f64().unwrap() >= 2.0 / 3.0, "the scripted expert solves pick-n-place: {out}");
    assert!(v["env_steps_per_s"].as_f64().unwrap() > 0.0);
    // Random actions do not put the mug on the plate.
    let out = ok(&["envs", "check", "--robot", "sphere", "--episodes", "2", "--policy", "random", "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["success_rate"], 0.0);
    assert_eq!(v["mean_length"], 100.0);
}

#[test]
fn unknown_config_key_is_rejected_by_name() {
    let dir = scratch("cfg");
    let cfg = dir.join("typo.yaml");
    let text = genflow::config::QUICKSTART.replace("episodes:", "episods:");
    std::fs::write(&cfg, text).unwrap();
    let err = fails(&["envs", "check", "--config", p(&cfg)]);
    assert!(err.contains("typo.yaml") && err.contains("episods") && err.contains("episodes"), "{err}");

    let wrong = dir.join("wrong.yaml");
    std::fs::write(&wrong, genflow::config::QUICKSTART.replace("size: 128", "size: huge")).unwrap();
    let err = fails(&["envs", "check", "--config", p(&wrong)]);
    assert!(err.contains("wrong.yaml") && err.contains("huge"), "{err}");

    let bad_task = dir.join("task.yaml");
    std::fs::write(&bad_task, genflow::config::QUICKSTART.replace("task: pick-n-place", "task: juggling")).unwrap();
    let err = fails(&["envs", "check", "--config", p(&bad_task)]);
    assert!(err.contains("task.yaml") && err.contains("envs.task") && err.contains("juggling"), "{err}");

    let snr = dir.join("snr.yaml");
    assert!(genflow::config::QUICKSTART.contains("min_snr_gamma: null"));
    std::fs::write(&snr, genflow::config::QUICKSTART.replace("min_snr_gamma: null", "min_snr_gamma: -1.0")).unwrap();
    let err = fails(&["envs", "check", "--config", p(&snr)]);
    assert!(err.contains("flow.min_snr_gamma") && err.contains("-1"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn missing_files_and_bad_mjcf_fail_clearly() {
    let err = fails(&["envs", "check", "--config", "/nonexistent/genflow.yaml"]);
    assert!(err.contains("/nonexistent/genflow.yaml"), "{err}");
    let err = fails(&["envs", "inspect", "/nonexistent/scene.xml"]);
    assert!(err.contains("/nonexistent/scene.xml") && err.contains("does not exist"), "{err}");
    let dir = scratch("mjcf");
    let bad = dir.join("broken.xml");
    std::fs::write(&bad, "<mujoco><worldbody><geom size='a'/></worldbody></mujoco>").unwrap();
    let err = fails(&["envs", "inspect", p(&bad)]);
    assert!(err.contains("broken.xml") && err.contains("size"), "MuJoCo's own message: {err}");
    let out = ok(&["envs", "inspect", "assets/scenes/pick_n_place_ur5.xml", "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert!(v["cameras"].as_array().unwrap().iter().any(|c| c == "overview"));
    let err = fails(&["envs", "check", "--task", "juggling"]);
    assert!(err.contains("juggling") && err.contains("pick-n-place"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn rollout_replays_actions_and_dumps_states() {
    let dir = scratch("rollout");
    let actions = dir.join("a.npy");
    let t = 12;
    let a: Vec<f64> = (0..t).flat_map(|i| [0.5, -0.2, if i < 6 { -1.0 } else { 1.0 }, 1.0]).collect();
    write_npy_f64(&actions, &[t, 4], &a).unwrap();
    let init = dir.join("init.yaml");
    std::fs::write(&init, "positions:\n  mug: [0.5, -0.05, 0.045]\n  plate: [0.55, 0.28, 0.005]\n").unwrap();
    let dump = dir.join("states.npz");
    ok(&["envs", "rollout", "--robot", "sphere", "--init", p(&init), "--actions", p(&actions), "--dump", p(&dump)]);
    let mut npz = NpzReader::open(&dump).unwrap();
    let objects = npz.f64_shaped("object_poses", &[t + 1, 1, 7]).unwrap();
    assert_eq!(&objects[0..3], &[0.5, -0.05, 0.045], "the explicit start is used");
    npz.f64_shaped("qpos", &[t + 1, 0]).unwrap();
    npz.f64_shaped("proprio", &[t + 1, 7]).unwrap();
    npz.f64_shaped("success", &[t + 1]).unwrap();
    assert_eq!(npz.f64_shaped("actions", &[t, 4]).unwrap(), a);
    let ee = npz.f64_shaped("ee_pos", &[t + 1, 3]).unwrap();
    assert!(ee[3 * t] > ee[0] + 0.1, "the hand moved along +x: {} -> {}", ee[0], ee[3 * t]);

    // Same seed, same result.
    let (d1, d2) = (dir.join("s1.npz"), dir.join("s2.npz"));
    ok(&["envs", "rollout", "--robot", "sphere", "--seed", "3", "--actions", p(&actions), "--dump", p(&d1)]);
    ok(&["envs", "rollout", "--robot", "sphere", "--seed", "3", "--actions", p(&actions), "--dump", p(&d2)]);
    let q1 = NpzReader::open(&d1).unwrap().f64("qpos").unwrap();
    let q2 = NpzReader::open(&d2).unwrap().f64("qpos").unwrap();
    assert_eq!(q1, q2);

    // Bad inputs name what is wrong, and leave no file behind.
    let wrong_shape = dir.join("w.npy");
    write_npy_f64(&wrong_shape, &[3, 7], &[0.0; 21]).unwrap();
    let out = dir.join("never.npz");
    let err = fails(&["envs", "rollout", "--robot", "sphere", "--seed", "1", "--actions", p(&wrong_shape), "--dump", p(&out)]);
    assert!(err.contains("w.npy") && err.contains("[T, 4]"), "{err}");
    let bad_init = dir.join("bad_init.yaml");
    std::fs::write(&bad_init, "positions:\n  cup: [0.5, 0.0, 0.045]\n").unwrap();
    let err = fails(&["envs", "rollout", "--robot", "sphere", "--init", p(&bad_init), "--actions", p(&actions), "--dump", p(&out)]);
    assert!(err.contains("bad_init.yaml") && err.contains("cup"), "{err}");
    assert!(!out.exists());
    std::fs::write(&bad_init, "positions:\n  mug: [.nan, 0.0, 0.045]\n  plate: [0.55, 0.28, 0.005]\n").unwrap();
    let err = fails(&["envs", "rollout", "--robot", "sphere", "--init", p(&bad_init), "--actions", p(&actions), "--dump", p(&out)]);
    assert!(err.contains("bad_init.yaml") && err.contains("positions.mug") && err.contains("finite"), "{err}");
    assert!(!out.exists());
    let err = fails(&["envs", "rollout", "--robot", "sphere", "--seed", "1", "--actions", p(&dir.join("none.npy")), "--dump", p(&out)]);
    assert!(err.contains("none.npy"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn render_writes_a_gif_of_an_expert_episode() {
    let dir = scratch("render");
    let gif = dir.join("ep.gif");
    let out = ok(&["render", "--robot", "ur5", "--seed", "2", "--size", "48", "--out", p(&gif), "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let bytes = std::fs::read(&gif).unwrap();
    assert!(bytes.starts_with(b"GIF89a"));
    assert!(v["frames"].as_u64().unwrap() > 10);
    let decoded = image::codecs::gif::GifDecoder::new(std::io::Cursor::new(bytes)).unwrap();
    use image::AnimationDecoder;
    assert_eq!(decoded.into_frames().count() as u64, v["frames"].as_u64().unwrap());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bench_sim_prints_throughputs() {
    let out = ok(&["bench", "sim", "--robot", "sphere", "--seconds", "0.2", "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    for key in ["physics_steps_per_s", "env_steps_per_s", "render_fps_128", "render_fps_480"] {
        assert!(v[key].as_f64().unwrap() > 0.0, "{key} in {out}");
    }
}

/// Bad action files for `envs rollout` are refused by name, with nothing
/// written: a column-major array (it would be read scrambled), a NaN, and
/// a truncated file.
#[test]
fn rollout_refuses_fortran_order_nan_and_truncated_actions() {
    let dir = scratch("bad-actions");
    let dump = dir.join("states.npz");
    let run = |actions: &Path| fails(&["envs", "rollout", "--robot", "sphere", "--seed", "1", "--actions", p(actions), "--dump", p(&dump)]);
    // A hand-written header: 3 x 4 float64 values in Fortran order.
    let fortran = dir.join("fortran.npy");
    let header = "{'descr': '<f8', 'fortran_order': True, 'shape': (3, 4), }";
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    let pad = (64 - (10 + header.len() + 1) % 64) % 64;
    let text = format!("{header}{}\n", " ".repeat(pad));
    bytes.extend((text.len() as u16).to_le_bytes());
    bytes.extend(text.as_bytes());
    for i in 0..12 {
        bytes.extend((i as f64 / 12.0).to_le_bytes());
    }
    std::fs::write(&fortran, &bytes).unwrap();
    let err = run(&fortran);
    assert!(err.contains("fortran.npy") && err.contains("Fortran-order"), "{err}");
    let nan = dir.join("nan.npy");
    write_npy_f64(&nan, &[2, 4], &[0.0, 0.0, 0.0, 1.0, 0.1, f64::NAN, 0.0, 1.0]).unwrap();
    let err = run(&nan);
    assert!(err.contains("nan.npy") && err.contains("row 1") && err.contains("finite"), "{err}");
    let cut = dir.join("cut.npy");
    let full = std::fs::read(&nan).unwrap();
    std::fs::write(&cut, &full[..full.len() - 20]).unwrap();
    let err = run(&cut);
    assert!(err.contains("cut.npy") && err.contains("truncated"), "{err}");
    assert!(!dump.exists(), "nothing is written on bad input");
}

/// `envs check` refuses zero episodes and bad noise, and reports its noise
/// and mishap counts.
#[test]
fn envs_check_with_action_noise_reports_mishaps() {
    let err = fails(&["envs", "check", "--robot", "sphere", "--episodes", "0"]);
    assert!(err.contains("--episodes") && err.contains("at least 1"), "{err}");
    let err = fails(&["envs", "check", "--robot", "sphere", "--episodes", "1", "--action-noise=-1"]);
    assert!(err.contains("--action-noise"), "{err}");
    let out = ok(&["envs", "check", "--task", "pick-n-place", "--robot", "ur5", "--episodes", "2", "--seed", "3", "--action-noise", "0.2", "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["action_noise"], 0.2);
    assert_eq!(v["noise_dims"], "position");
    assert_eq!(v["sunk_episodes"], 0, "{out}");
    assert_eq!(v["launched_episodes"], 0, "{out}");
    assert_eq!((v["failed_episodes"].as_u64(), v["failed_then_succeeded"].as_u64()), (Some(0), Some(0)), "the expert knocks no mug over: {out}");
    assert!(v["success_rate"].as_f64().unwrap() > 0.0, "the expert still succeeds under noise 0.2: {out}");
}

/// `rl.keypoints` in a config is held to what the --keypoints flag allows.
#[test]
fn config_keypoints_outside_the_ablation_are_refused() {
    let dir = scratch("keypoints");
    for k in ["7", "100000"] {
        let cfg = dir.join(format!("k{k}.yaml"));
        let quickstart = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/quickstart.yaml")).unwrap();
        assert!(quickstart.contains("\n  keypoints: 128"));
        std::fs::write(&cfg, quickstart.replace("\n  keypoints: 128", &format!("\n  keypoints: {k}"))).unwrap();
        let out = dir.join(format!("run{k}"));
        let err = fails(&["train-rl", "--config", p(&cfg), "--reward", "sparse", "--obs", "state", "--out", p(&out)]);
        assert!(err.contains("rl.keypoints") && err.contains("32, 64 or 128"), "{err}");
        assert!(!out.exists(), "nothing written for a refused config");
    }
}

/// `render --size 0` and `collect --workers 0` are refused by flag, with
/// nothing written.
#[test]
fn zero_sizes_and_zero_workers_are_refused() {
    let dir = scratch("zeros");
    let gif = dir.join("ep.gif");
    let err = fails(&["render", "--robot", "sphere", "--seed", "1", "--size", "0", "--out", p(&gif)]);
    assert!(err.contains("--size") && err.contains("16..=640"), "{err}");
    assert!(!gif.exists());
    let data = dir.join("data");
    let err = fails(&["collect", "--episodes-per-task", "1", "--workers", "0", "--out", p(&data)]);
    assert!(err.contains("--workers") && err.contains("at least 1"), "{err}");
    assert!(!data.exists(), "nothing written for a refused collect");
}

/// `--dump` naming a folder is refused before the rollout, with no
/// temporary file left in it.
#[test]
fn rollout_dump_into_a_folder_is_refused_cleanly() {
    let dir = scratch("dump-dir");
    let actions = dir.join("a.npy");
    write_npy_f64(&actions, &[2, 4], &[0.0; 8]).unwrap();
    let target = dir.join("out");
    std::fs::create_dir_all(&target).unwrap();
    let err = fails(&["envs", "rollout", "--robot", "sphere", "--seed", "1", "--actions", p(&actions), "--dump", p(&target)]);
    assert!(err.contains("--dump") && err.contains("folder"), "{err}");
    let left: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).filter(|n| n.contains(".tmp")).collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
}

/// train-rl with a flow checkpoint that is not a flow model fails before
/// writing its run folder, so a corrected rerun into it starts clean.
#[test]
fn train_rl_with_a_bad_flow_checkpoint_writes_nothing() {
    let dir = scratch("bad-flow");
    let flow = dir.join("not-a-flow-model");
    std::fs::create_dir_all(&flow).unwrap();
    std::fs::write(flow.join("state.json"), "{\"completed\": [").unwrap();
    let out = dir.join("run");
    let err = fails(&["train-rl", "--flow-checkpoint", p(&flow), "--out", p(&out), "--frames", "100"]);
    assert!(err.contains("state.json") && err.contains("not a valid train-flow state"), "{err}");
    assert!(!out.exists(), "the run folder was written before the flow model was checked");
}

/// `flow.vae.batch: 0` is refused by key before anything is written.
#[test]
fn a_zero_flow_batch_is_refused_by_key() {
    let dir = scratch("flow-batch");
    let quickstart = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/quickstart.yaml")).unwrap();
    let start = quickstart.find("  vae: {").expect("a vae stage line");
    let line_end = start + quickstart[start..].find('\n').unwrap();
    let line = &quickstart[start..line_end];
    let batch = line.find("batch: ").expect("the vae stage sets its batch");
    let digits = line[batch + 7..].find(|c: char| !c.is_ascii_digit()).unwrap();
    let edited = format!("{}{}0{}", &quickstart[..start], &line[..batch + 7], &quickstart[start + batch + 7 + digits..]);
    let cfg = dir.join("zero.yaml");
    std::fs::write(&cfg, edited).unwrap();
    let out = dir.join("flow");
    let err = fails(&["train-flow", "--config", p(&cfg), "--dataset", p(&dir.join("no-data")), "--out", p(&out)]);
    assert!(err.contains("flow.vae.batch") && err.contains("at least 1"), "{err}");
    assert!(!out.exists(), "nothing written for a refused config");
}

/// `--set key.path=value` overrides any config key, and refuses keys that
/// do not exist and values of the wrong type, by name.
#[test]
fn set_overrides_any_config_key_by_path() {
    let out = ok(&["envs", "check", "--robot", "sphere", "--episodes", "1", "--set", "envs.task=opening", "--json"]);
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["task"], "opening", "{out}");
    let err = fails(&["envs", "check", "--episodes", "1", "--set", "rl.framez=3"]);
    assert!(err.contains("rl.framez") && err.contains("no key 'framez'") && err.contains("frames"), "{err}");
    let err = fails(&["envs", "check", "--episodes", "1", "--set", "rl.frames=abc"]);
    assert!(err.contains("rl.frames=abc") && err.contains("expected usize"), "{err}");
    let err = fails(&["envs", "check", "--episodes", "1", "--set", "rl.frames=0"]);
    assert!(err.contains("rl.frames") && err.contains("at least 1"), "validated after the override: {err}");
    let err = fails(&["envs", "check", "--episodes", "1", "--set", "rl.height_target=[0.2,0.1]"]);
    assert!(err.contains("rl.height_target") && err.contains("low < high"), "{err}");
    let err = fails(&["envs", "check", "--episodes", "1", "--set", "rl.frames"]);
    assert!(err.contains("key.path=value"), "{err}");
}
