//! `train-flow`, `generate` and `eval flow` through the binary, on a tiny
//! dataset and model: every stage runs, files appear, a killed run resumes.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::{csv_without, genflow, ok, same_file, scratch};



/// The quickstart config shrunk: 64 px, an 8 x 8 grid, 4 flow frames, a tiny model, few steps.
fn tiny_config(dir: &Path, steps: usize) -> PathBuf {
    let q = genflow::config::QUICKSTART;
    let mut text = q
        .replace("episodes_per_task: 50", "episodes_per_task: 5")
        .replace("size: 128                # square", "size: 64                # square")
        .replace("t: 32 ", "t: 4 ")
        .replace("grid_h: 32", "grid_h: 8")
        .replace("grid_w: 32", "grid_w: 8")
        .replace("robots: []", "robots: [sphere]")
        .replace("levels: 3              # 32x32", "levels: 2              # 8x8")
        .replace("channels: 32\n", "channels: 16\n")
        .replace("dim: 64", "dim: 16")
        .replace("keypoint_stride: 4", "keypoint_stride: 2")
        .replace("ddim_steps: 25", "ddim_steps: 3")
        .replace("holdout_every: 4 ", "holdout_every: 5 ")
        .replace("val_every: 50", "val_every: 2")
        .replace("checkpoint_every: 100", "checkpoint_every: 2");
    for stage in ["vae", "decoder", "spatial", "motion", "joint"] {
        let start = text.find(&format!("  {stage}: {{steps: ")).unwrap();
        let end = start + text[start..].find('}').unwrap() + 1;
        text.replace_range(start..end, &format!("  {stage}: {{steps: {steps}, lr: 1.0e-3, batch: 2}}"));
    }
    let path = dir.join("tiny.yaml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn train_generate_and_evaluate_on_a_tiny_dataset() {
    let dir = scratch("train");
    let cfg = tiny_config(&dir, 4);
    let (c, d, run) = (cfg.to_str().unwrap(), dir.join("data"), dir.join("run"));
    ok(&["collect", "--config", c, "--out", d.to_str().unwrap()]);
    let out = ok(&["train-flow", "--config", c, "--dataset", d.to_str().unwrap(), "--out", run.to_str().unwrap(), "--json"]);
    let stages: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let names: Vec<&str> = stages.as_array().unwrap().iter().map(|s| s["stage"].as_str().unwrap()).collect();
    assert_eq!(names, ["vae", "decoder", "spatial", "motion"]);
    for f in ["metrics.csv", "loss.png", "autoencoder.safetensors", "denoiser.safetensors", "state.json", "config.json"] {
        assert!(run.join(f).is_file(), "{f} missing");
    }
    let csv = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 4 * 2, "two metric rows per stage:\n{csv}");
    // Done stages are not redone.
    let again = ok(&["train-flow", "--config", c, "--dataset", d.to_str().unwrap(), "--out", run.to_str().unwrap(), "--json"]);
    assert_eq!(std::fs::read_to_string(run.join("metrics.csv")).unwrap(), csv);
    assert!(again.contains("motion"));

    let eval = ok(&["eval", "flow", "--checkpoint", run.to_str().unwrap(), "--dataset", d.to_str().unwrap(), "--json"]);
    let e: serde_json::Value = serde_json::from_str(eval.trim()).unwrap();
    let rows: Vec<(&str, f64)> = e["rows"].as_array().unwrap().iter().map(|r| (r["name"].as_str().unwrap(), r["errors"]["ade"].as_f64().unwrap())).collect();
    let names: Vec<&str> = rows.iter().map(|r| r.0).collect();
    // The quickstart's end-point head and anchor (spatial trains the head, motion keeps it): the unanchored model has a row.
    assert_eq!(names, ["model", "model, no text", "model, no image", "model, no keypoints", "model, no end anchor", "autoencoder", "oracle points", "mean flow", "zero motion"], "{eval}");
    assert!(rows.iter().all(|r| r.1.is_finite()), "{eval}");
    assert_ne!(rows[0].1, rows[4].1, "the anchor moves the flow");
    assert!(e["end_point_error"].as_f64().is_some_and(|px| px.is_finite() && px >= 0.0), "the head's own error: {eval}");
    assert!(run.join("eval_flow.png").is_file());
    let flow = dir.join("g.npz");
    ok(&["generate", "--checkpoint", run.to_str().unwrap(), "--robot", "sphere", "--seed", "2", "--out", flow.to_str().unwrap()]);
    let mut z = genflow::io::NpzReader::open(&flow).unwrap();
    z.f64_shaped("flow", &[3, 4, 8, 8]).unwrap();
    assert!(dir.join("g.png").is_file() && dir.join("g.gif").is_file());

    // Centred latents with another target: trained, recorded, sampled with averaged draws.
    let centred = dir.join("centred");
    ok(&["train-flow", "--config", c, "--dataset", d.to_str().unwrap(), "--out", centred.to_str().unwrap(), "--stage", "joint",
        "--set", "flow.model.centre_latents=true", "--set", "flow.model.prediction=v"]);
    let st: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(centred.join("state.json")).unwrap()).unwrap();
    assert_eq!(st["latent_mean"].as_array().map(|m| m.len()), Some(4 * 4 * 2 * 2), "[T, c, h, w] means");
    let eval = ok(&["eval", "flow", "--checkpoint", centred.to_str().unwrap(), "--dataset", d.to_str().unwrap(), "--samples", "2", "--no-ablations", "--json"]);
    let e: serde_json::Value = serde_json::from_str(eval.trim()).unwrap();
    assert_eq!(e["samples"], 2);
    assert_eq!(e["rows"].as_array().unwrap().len(), 6, "{eval}");
    // Sampling settings other than the run's: recorded, and they change the draw.
    let other = ok(&["eval", "flow", "--checkpoint", centred.to_str().unwrap(), "--dataset", d.to_str().unwrap(), "--samples", "2", "--no-ablations", "--guidance", "0", "--ddim-steps", "2", "--json"]);
    let o: serde_json::Value = serde_json::from_str(other.trim()).unwrap();
    assert_eq!((o["guidance"].as_f64(), o["ddim_steps"].as_u64()), (Some(0.0), Some(2)), "{other}");
    assert_ne!(o["rows"][0]["errors"], e["rows"][0]["errors"], "the model row with other sampling settings");
    assert_eq!(o["rows"][2]["name"], "autoencoder");
    assert_eq!(o["rows"][2]["errors"], e["rows"][2]["errors"], "the autoencoder's row does not sample");
    for (flag, value) in [("--guidance", "-1"), ("--ddim-steps", "0")] {
        let bad = genflow(&["eval", "flow", "--checkpoint", centred.to_str().unwrap(), "--dataset", d.to_str().unwrap(), &format!("{flag}={value}")]);
        assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains(flag), "{flag} {value}");
    }
    let bad = genflow(&["train-flow", "--config", c, "--dataset", d.to_str().unwrap(), "--out", dir.join("bad").to_str().unwrap(), "--set", "flow.model.samples=0"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("flow.model.samples"));
    assert!(!dir.join("bad").exists(), "nothing written for a refused config");
    let bad = genflow(&["train-flow", "--config", c, "--dataset", d.to_str().unwrap(), "--out", dir.join("bad").to_str().unwrap(), "--set", "flow.model.conditioning.end_point=false"]);
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && err.contains("flow.model.end_anchor") && err.contains("flow.model.conditioning.end_point"), "{err}");
    assert!(!dir.join("bad").exists(), "nothing written for a refused config");

    // Another config into the same run folder is refused.
    let other = dir.join("other.yaml");
    std::fs::write(&other, std::fs::read_to_string(&cfg).unwrap().replace("cond_drop: 0.1", "cond_drop: 0.2")).unwrap();
    let out = genflow(&["train-flow", "--config", other.to_str().unwrap(), "--dataset", d.to_str().unwrap(), "--out", run.to_str().unwrap()]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("another config"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_killed_training_resumes_from_its_last_checkpoint() {
    let dir = scratch("train-kill");
    let cfg = tiny_config(&dir, 400);
    let (c, d, run) = (cfg.to_str().unwrap(), dir.join("data"), dir.join("run"));
    ok(&["collect", "--config", c, "--out", d.to_str().unwrap()]);
    let mut child = Command::new(env!("CARGO_BIN_EXE_genflow"))
        .args(["train-flow", "--config", c, "--dataset", d.to_str().unwrap(), "--out", run.to_str().unwrap(), "--stage", "vae"])
        .spawn()
        .unwrap();
    let state = run.join("state.json");
    let t0 = std::time::Instant::now();
    let at = loop {
        if let Ok(s) = std::fs::read_to_string(&state) {
            let v: serde_json::Value = serde_json::from_str(&s).unwrap_or_default();
            if let Some(step) = v["current"][1].as_u64().filter(|&s| s >= 6) {
                break step;
            }
        }
        assert!(t0.elapsed().as_secs() < 120, "no checkpoint appeared");
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    child.kill().unwrap();
    child.wait().unwrap();
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&state).unwrap()).unwrap();
    let saved = v["current"][1].as_u64().unwrap();
    assert!(saved >= at && saved < 400, "killed mid-stage at step {saved}");
    // Resume with fewer remaining steps: only the rest of the stage runs.
    let cfg2 = dir.join("tiny.yaml");
    let out = ok(&["train-flow", "--config", cfg2.to_str().unwrap(), "--dataset", d.to_str().unwrap(), "--out", run.to_str().unwrap(), "--stage", "vae", "--json"]);
    let rows = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let column = rows.lines().next().unwrap().split(',').position(|c| c == "step").expect("a step column");
    let first_step: u64 = rows.lines().nth(1).unwrap().split(',').nth(column).unwrap().parse().unwrap();
    assert_eq!(first_step, 2, "the metrics of the first run are kept");
    assert!(out.contains("\"steps\":400"), "{out}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&state).unwrap()).unwrap();
    assert_eq!(v["completed"][0], "vae");
    // It ends as the uninterrupted run does: the same weights, AdamW moments and rows.
    let straight = dir.join("straight");
    ok(&["train-flow", "--config", c, "--dataset", d.to_str().unwrap(), "--out", straight.to_str().unwrap(), "--stage", "vae", "--json"]);
    same_file(&straight, &run, "autoencoder.safetensors");
    same_file(&straight, &run, "optimizer.bpk");
    assert_eq!(csv_without(&straight.join("metrics.csv"), "steps_per_s"), csv_without(&run.join("metrics.csv"), "steps_per_s"));
    std::fs::remove_dir_all(&dir).ok();
}

/// With `flow.ema_decay` the denoiser's moving average is kept beside its
/// weights and saved with every checkpoint; a run stopped between stages
/// and killed mid-stage ends with the same weights, average and AdamW
/// moments as one that ran straight through, and its weights are those of
/// training without the average.
#[test]
fn the_weights_average_is_kept_and_resumed_exactly() {
    let dir = scratch("train-ema");
    let cfg = tiny_config(&dir, 400);
    let text = std::fs::read_to_string(&cfg).unwrap().replace("  vae: {steps: 400,", "  vae: {steps: 10,");
    std::fs::write(&cfg, text).unwrap();
    let (c, d, run) = (cfg.to_str().unwrap(), dir.join("data"), dir.join("run"));
    ok(&["collect", "--config", c, "--out", d.to_str().unwrap()]);
    let args = |out: &Path| -> Vec<String> {
        ["train-flow", "--config", c, "--dataset", d.to_str().unwrap(), "--out", out.to_str().unwrap(), "--stage", "joint", "--set", "flow.ema_decay=0.9"].iter().map(|s| s.to_string()).collect()
    };
    // The vae stage in a process of its own, so that the joint stage starts in a fresh one.
    let vae_args = args(&run).into_iter().map(|a| if a == "joint" { "vae".to_string() } else { a }).collect::<Vec<_>>();
    ok(&vae_args.iter().map(|s| s.as_str()).collect::<Vec<_>>());
    let mut child = Command::new(env!("CARGO_BIN_EXE_genflow")).args(args(&run)).spawn().unwrap();
    let state = run.join("state.json");
    let t0 = std::time::Instant::now();
    loop {
        if let Ok(s) = std::fs::read_to_string(&state) {
            let v: serde_json::Value = serde_json::from_str(&s).unwrap_or_default();
            if v["current"][0] == "joint" && v["current"][1].as_u64().is_some_and(|s| s >= 6) {
                break;
            }
        }
        assert!(t0.elapsed().as_secs() < 120, "no joint checkpoint appeared");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&state).unwrap()).unwrap();
    assert!(v["current"][1].as_u64().unwrap() < 400, "killed mid-stage: {v}");
    let argv = args(&run);
    ok(&argv.iter().map(|s| s.as_str()).collect::<Vec<_>>());
    let straight = dir.join("straight");
    let argv = args(&straight);
    ok(&argv.iter().map(|s| s.as_str()).collect::<Vec<_>>());
    for file in ["denoiser.safetensors", "denoiser_ema.safetensors", "optimizer.bpk"] {
        same_file(&straight, &run, file);
    }
    assert_ne!(std::fs::read(run.join("denoiser.safetensors")).unwrap(), std::fs::read(run.join("denoiser_ema.safetensors")).unwrap(), "the average is not the last weights");
    // Keeping the average changes nothing in training: without it, the same weights.
    let plain = dir.join("plain");
    let argv: Vec<String> = args(&plain).into_iter().take(9).collect();
    assert_eq!(argv.last().map(String::as_str), Some("joint"));
    ok(&argv.iter().map(|s| s.as_str()).collect::<Vec<_>>());
    same_file(&plain, &run, "denoiser.safetensors");
    assert!(!plain.join("denoiser_ema.safetensors").exists());
    // Sampling reads the average; a bad decay is refused before anything is written.
    let eval = ok(&["eval", "flow", "--checkpoint", run.to_str().unwrap(), "--dataset", d.to_str().unwrap(), "--no-ablations", "--json"]);
    let e: serde_json::Value = serde_json::from_str(eval.trim()).unwrap();
    assert_eq!(e["weights"], "average", "{eval}");
    let eval = ok(&["eval", "flow", "--checkpoint", plain.to_str().unwrap(), "--dataset", d.to_str().unwrap(), "--no-ablations", "--json"]);
    let e: serde_json::Value = serde_json::from_str(eval.trim()).unwrap();
    assert_eq!(e["weights"], "last", "{eval}");
    let bad = genflow(&["train-flow", "--config", c, "--dataset", d.to_str().unwrap(), "--out", dir.join("bad").to_str().unwrap(), "--set", "flow.ema_decay=1.0"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("flow.ema_decay"));
    assert!(!dir.join("bad").exists());
    std::fs::remove_dir_all(&dir).ok();
}

/// A run folder that no longer matches (another dataset, a corrupt record
/// or weights file) is refused with the file named, not trained into.
#[test]
fn mismatched_or_corrupt_run_folders_are_refused_by_name() {
    let dir = scratch("train-bad");
    let cfg = tiny_config(&dir, 2);
    let c = cfg.to_str().unwrap();
    let (d, other, run) = (dir.join("data"), dir.join("other"), dir.join("run"));
    ok(&["collect", "--config", c, "--out", d.to_str().unwrap()]);
    ok(&["collect", "--config", c, "--episodes-per-task", "2", "--out", other.to_str().unwrap()]);
    let train = |data: &Path| genflow(&["train-flow", "--config", c, "--dataset", data.to_str().unwrap(), "--out", run.to_str().unwrap(), "--stage", "joint"]);
    let err_of = |o: Output| {
        assert!(!o.status.success(), "accepted: {}", String::from_utf8_lossy(&o.stdout));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    assert!(train(&d).status.success());
    let err = err_of(train(&other));
    assert!(err.contains("trained on the dataset") && err.contains("other"), "{err}");

    // A finished run whose denoiser file was damaged is not "trained".
    let weights = run.join("denoiser.safetensors");
    let good = std::fs::read(&weights).unwrap();
    std::fs::write(&weights, &good[..good.len() / 2]).unwrap();
    let err = err_of(train(&d));
    assert!(err.contains("denoiser.safetensors"), "{err}");
    std::fs::write(&weights, &good).unwrap();
    assert!(train(&d).status.success());

    for file in ["state.json", "config.json"] {
        let path = run.join(file);
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::write(&path, &text[..text.len() / 2]).unwrap();
        let err = err_of(train(&d));
        assert!(err.contains(&path.display().to_string()), "{file} not named: {err}");
        std::fs::write(&path, text).unwrap();
    }
    std::fs::remove_dir_all(&dir).ok();
}
