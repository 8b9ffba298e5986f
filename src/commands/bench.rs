//! `genflow bench sim|collect|flow`: runs the library's benchmarks and prints them.

use anyhow::Result;

use super::emit;
use crate::bench::collect::CollectBenchRow;
use crate::bench::flow::FlowBench;
use crate::bench::sim::SimBench;
use crate::robots::RobotKind;
use crate::sim::RenderQuality;

pub fn sim(task: &str, robot: RobotKind, seconds: f64, quality: RenderQuality, json: bool) -> Result<SimBench> {
    let b = crate::bench::sim::run(task, robot, seconds, quality)?;
    emit(&b, json, |b| {
        let mut text = format!(
            "{} on {}: {:.0} physics steps/s, {:.1} env steps/s (expert, no rendering), render {:.1} frames/s at 128 px, {:.1} at 480 px, {:.1} at 128 px with depth + segmentation\n",
            b.task, b.robot, b.physics_steps_per_s, b.env_steps_per_s, b.render_fps_128, b.render_fps_480, b.render_depth_seg_fps_128
        );
        text += &format!("an RGB frame, ms (mean of {}):\n{:>5} {:<15} {:>12} {:>8} {:>9} {:>8} {:>8}", crate::bench::sim::PROFILE_FRAMES, "size", "setting", "scene update", "draw", "read-back", "convert", "total");
        for r in &b.frame_profile {
            text += &format!(
                "\n{:>5} {:<15} {:>12.2} {:>8.2} {:>9.2} {:>8.2} {:>8.2}",
                r.size, r.setting.name(), r.scene_update_ms, r.draw_ms, r.read_back_ms, r.convert_ms, r.total_ms
            );
        }
        text
    })?;
    Ok(b)
}

pub fn collect(cfg: &crate::config::Config, episodes: usize, sizes: &[usize], json: bool) -> Result<Vec<CollectBenchRow>> {
    let rows = crate::bench::collect::run(cfg, episodes, sizes)?;
    if json {
        println!("{}", serde_json::to_string(&rows)?);
    } else {
        println!("{:>7} {:>5} {:>8} {:>8} {:>11} {:>9}", "workers", "size", "episodes", "seconds", "episodes/s", "frames/s");
        for r in &rows {
            println!("{:>7} {:>5} {:>8} {:>8.1} {:>11.2} {:>9.1}", r.workers, r.size, r.episodes, r.seconds, r.episodes_per_s, r.frames_per_s);
        }
    }
    Ok(rows)
}

pub fn flow(cfg: &crate::config::Config, label: &'static str, steps: usize, paper: bool, only: &[crate::bench::flow::FlowBenchStage], json: bool) -> Result<FlowBench> {
    let out = crate::bench::flow::run(cfg, label, steps, paper, only)?;
    emit(&out, json, |o| {
        let mut s = format!("{:<11} {:<8} {:>5} {:>10}\n", "config", "stage", "batch", "steps/s");
        for r in &o.training {
            s.push_str(&format!("{:<11} {:<8} {:>5} {:>10.3}\n", r.config, r.stage, r.batch, r.steps_per_s));
        }
        for (c, secs) in &o.generate_seconds {
            s.push_str(&format!("{c}: {secs:.2} s per generated flow (DDIM)\n"));
        }
        s.trim_end().to_string()
    })?;
    Ok(out)
}
