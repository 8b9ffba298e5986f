//! `genflow pipeline`: collect -> train-flow -> train-rl -> eval for the
//! config's RL task, everything from one config, into one folder, with a
//! `report.md` that gives the figures and says where each artefact is.
//! Every stage resumes, so a killed pipeline started again goes on.

use anyhow::Result;
use std::path::Path;
use std::time::Instant;

use crate::config::Config;
use crate::io::write_atomic;
use crate::nn::ComputeDevice;
use crate::tasks::ExpertNoise;

pub use crate::config::PipelineConfig;

pub fn run(cfg: &Config, config_path: Option<&Path>, out: &Path, kind: ComputeDevice, json: bool) -> Result<()> {
    let t0 = Instant::now();
    std::fs::create_dir_all(out)?;
    let mut times: Vec<(&str, f64)> = Vec::new();
    let dataset = out.join("dataset");
    let flow_dir = out.join("flow-model");
    let rl_dir = out.join("rl");
    let noise = ExpertNoise { std: cfg.envs.expert_noise_std, offset: cfg.envs.expert_noise_offset };

    eprintln!("[1/4] collect -> {}", dataset.display());
    let t = Instant::now();
    let collected = super::collect::run(&cfg.collect, cfg.seed, noise, &dataset, crate::collect::Shard::ALL, json)?;
    times.push(("collect", t.elapsed().as_secs_f64()));

    eprintln!("[2/4] train-flow -> {}", flow_dir.display());
    let t = Instant::now();
    let rows = crate::diffusion::train(&cfg.flow, &dataset, &flow_dir, cfg.pipeline.flow_stage, kind, cfg.seed, super::report_for(json))?;
    super::train::summarise(&rows, &flow_dir, json)?;
    // The ablation rows would triple the evaluation; `eval flow` has them.
    let flow_eval = super::flow::eval(&flow_dir, &dataset, cfg.seed, crate::diffusion::EvalOptions { ablations: false, samples: None, guidance: None, ddim_steps: None }, kind, json)?;
    times.push(("train-flow + eval flow", t.elapsed().as_secs_f64()));

    eprintln!("[3/4] train-rl -> {}", rl_dir.display());
    let t = Instant::now();
    let mut rl = cfg.rl.clone();
    rl.flow_checkpoint = Some(flow_dir.clone());
    let trained = super::rl::train_rl(&rl, cfg.seed, &rl_dir, kind, json)?;
    times.push(("train-rl", t.elapsed().as_secs_f64()));

    eprintln!("[4/4] eval -> {}", rl_dir.display());
    let t = Instant::now();
    let ev = super::rl::eval_policy(&rl_dir, cfg.pipeline.eval_episodes, None, false, crate::rl::EvalStarts::HeldOut, None, kind, json)?;
    times.push(("eval", t.elapsed().as_secs_f64()));
    let total = t0.elapsed().as_secs_f64();

    let rate = ev.rows.first().map(|r| r.success_rate).unwrap_or(0.0);
    let mut md = String::new();
    md.push_str(&format!("# genflow pipeline: {} on {}\n\n", rl.task, rl.robot));
    md.push_str(&format!(
        "Config: {}. Reward `{}`, observation `{}`, {} frames.\n\n",
        config_path.map(|p| p.display().to_string()).unwrap_or_else(|| "the embedded quickstart".into()),
        rl.reward.name(),
        rl.obs.name(),
        trained.frames
    ));
    md.push_str(&format!("**Success rate: {:.0}%** over {} evaluation episodes (held-out starts).\n\n", 100.0 * rate, ev.episodes));
    let departures = [cfg.flow.model.departures(), rl.departures()].concat();
    if departures.is_empty() {
        md.push_str("Trained as the paper trains: no option away from its method is set.\n\n");
    } else {
        md.push_str("**Departures from the paper** (options this config sets; the figures without them are in docs/results/flow-model.md and docs/results/rl-pick-n-place.md):\n\n");
        for d in &departures {
            md.push_str(&format!("- {d}\n"));
        }
        md.push('\n');
    }
    if let Some(r) = ev.rows.first() {
        md.push_str(&format!("How the episodes ended: {}.\n\n", r.outcomes.describe()));
    }
    match &ev.policy.best {
        Some(b) => md.push_str(&format!(
            "The policy evaluated is the run's best: the networks at frame {}, which scored {:.0}% at its training evaluation (starts of their own, not the held-out ones above).\n\n",
            b.frame,
            100.0 * b.success_rate
        )),
        None => md.push_str("The policy evaluated is the last one of the run.\n\n"),
    }
    md.push_str("| stage | seconds |\n|---|---|\n");
    for (s, secs) in &times {
        md.push_str(&format!("| {s} | {secs:.0} |\n"));
    }
    md.push_str(&format!("| total | {total:.0} |\n\n"));
    if trained.profile.agent_steps > 0 {
        md.push_str(&format!("train-rl, {:.0} frames/s, part by part (timed inside its loop):\n\n| part | time | unit |\n|---|---|---|\n", trained.frames_per_s));
        for (what, value, unit) in trained.profile.rows() {
            md.push_str(&format!("| {what} | {value:.2} | {unit} |\n"));
        }
        md.push('\n');
    }
    md.push_str(&format!(
        "Dataset: {} episodes kept, {:.1} episodes/s.\n\nFlow model, {} held-out episodes (pixels at {} px):\n\n| flow | ADE | FDE | centroid translation error | centroid error at the last frame |\n|---|---|---|---|---|\n",
        collected.kept.values().sum::<usize>(),
        collected.episodes_per_s,
        flow_eval.episodes,
        cfg.collect.size,
    ));
    for r in &flow_eval.rows {
        md.push_str(&format!("| {} | {:.2} | {:.2} | {:.2} | {:.2} |\n", r.name, r.errors.ade, r.errors.fde, r.errors.translation_error, r.errors.end_translation_error));
    }
    md.push('\n');
    md.push_str("Evaluation during training:\n\n| frame | success | mean return |\n|---|---|---|\n");
    for e in &trained.evals {
        md.push_str(&format!("| {} | {:.0}% | {:.2} |\n", e.frame, 100.0 * e.success_rate, e.mean_return));
    }
    md.push_str("\n## Artefacts\n\n");
    let rel = |p: &Path| p.strip_prefix(out).unwrap_or(p).display().to_string();
    md.push_str(&format!("- dataset: `{}`\n", rel(&dataset)));
    md.push_str(&format!("- flow model: `{}` (loss curve `loss.png`, generated beside true tracks `{}`)\n", rel(&flow_dir), rel(Path::new(&flow_eval.picture))));
    md.push_str(&format!("- policy: `{}` (`train.csv`, `eval.csv`)\n", rel(&rl_dir)));
    md.push_str("\n![success rate](rl/success.png)\n\n_Evaluation success (blue) and training success over the last 20 episodes (orange) against frames._\n\n");
    md.push_str("![reward terms](rl/rewards.png)\n\n_Per-episode reward terms: reaching (blue), sub-goal (orange), flow (green), success (red)._\n\n");
    if let Some(g) = &ev.gif {
        md.push_str(&format!("![rollout]({})\n\n_A rollout with the generated (yellow) and the tracked (cyan) keypoints._\n", rel(Path::new(g))));
    }
    let report = out.join("report.md");
    write_atomic(&report, md.as_bytes())?;
    println!("pipeline done in {:.0} s: success {:.0}% over {} episodes; report {}", total, 100.0 * rate, ev.episodes, report.display());
    Ok(())
}
