//! Configuration files (`configs/*.yaml`): serde structs that reject unknown
//! keys. Errors name the file, the key and what was expected. The
//! quickstart config is embedded, so commands run without any file.

use anyhow::{anyhow, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The quickstart configuration, built into the binary.
pub const QUICKSTART: &str = include_str!("../configs/quickstart.yaml");
/// The paper-sized configuration, built in for `bench`.
pub const PAPER: &str = include_str!("../configs/paper.yaml");

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Seed of everything random.
    pub seed: u64,
    pub envs: EnvsConfig,
    pub collect: crate::collect::CollectConfig,
    pub flow: crate::diffusion::TrainFlowConfig,
    pub rl: crate::rl::RlConfig,
    /// The learned tracker (a config without the section gets the quickstart's).
    #[serde(default = "quickstart_tracker")]
    pub tracker: crate::tracker::TrackerConfig,
    pub pipeline: PipelineConfig,
}

/// Defaults for the `envs` and `render` commands.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvsConfig {
    /// Task and robot when the command line names none.
    pub task: String,
    pub robot: crate::robots::RobotKind,
    /// Episodes of `envs check`.
    pub episodes: usize,
    /// Image size (square) of renders and GIFs.
    pub size: usize,
    /// Scripted-expert noise: std of the per-step translation noise (m)
    /// and the largest per-episode target offset (m).
    pub expert_noise_std: f64,
    pub expert_noise_offset: f64,
}

fn quickstart_tracker() -> crate::tracker::TrackerConfig {
    Config::quickstart().tracker
}

impl Config {
    pub fn quickstart() -> Self {
        parse_yaml(QUICKSTART, "configs/quickstart.yaml (embedded)").expect("the embedded quickstart config parses")
    }

    pub fn paper() -> Self {
        parse_yaml(PAPER, "configs/paper.yaml (embedded)").expect("the embedded paper config parses")
    }

    /// Loads `path`, or the embedded quickstart config when `None`.
    pub fn load(path: Option<&Path>) -> Result<Self> {
        Self::load_with(path, &[])
    }

    /// Loads `path` (or the embedded quickstart config) with `key.path=value`
    /// overrides applied in order (the command line's `--set`), then
    /// validates the result.
    pub fn load_with(path: Option<&Path>, sets: &[String]) -> Result<Self> {
        let (mut cfg, name) = match path {
            None => (Self::quickstart(), "the embedded quickstart config".to_string()),
            Some(path) => (Self::read_file(path, &mut vec![])?, path.display().to_string()),
        };
        for set in sets {
            cfg = cfg.with_set(set)?;
        }
        cfg.validate().with_context(|| format!("invalid config {name}{}", if sets.is_empty() { String::new() } else { format!(" with --set {}", sets.join(" --set ")) }))?;
        Ok(cfg)
    }

    /// A whole config file, or one that names a `base` and the keys it
    /// changes (`DerivedConfig`), read through its bases; `chain` holds the
    /// files that named this one as their base.
    fn read_file(path: &Path, chain: &mut Vec<std::path::PathBuf>) -> Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read config file {}", path.display()))?;
        let file = path.display().to_string();
        let tree: serde_json::Value = parse_yaml(&text, &file)?;
        if tree.get("base").is_none() {
            return parse_yaml(&text, &file);
        }
        let derived: DerivedConfig = parse_yaml(&text, &file)?;
        chain.push(path.canonicalize().unwrap_or_else(|_| path.to_path_buf()));
        let mut cfg = match derived.base.as_str() {
            "quickstart" => Self::quickstart(),
            "paper" => Self::paper(),
            other => {
                let base = path.parent().unwrap_or(Path::new(".")).join(other);
                if base.canonicalize().is_ok_and(|b| chain.contains(&b)) {
                    return Err(anyhow!("{file}: base: {other}: the chain of bases comes back to {}", base.display()));
                }
                Self::read_file(&base, chain).with_context(|| format!("{file}: base: {other}"))?
            }
        };
        for (key, value) in &derived.set {
            cfg = cfg.with_value(key, value.clone(), &value.to_string()).with_context(|| format!("{file}: set"))?;
        }
        Ok(cfg)
    }

    /// This config with one `key.path=value` override: the key must exist
    /// (`rl.frames`, `collect.robots`, ...), the value is read as YAML
    /// (`0.5`, `true`, `[sphere, ur5]`, `ur5`) and must fit the key's type.
    pub fn with_set(&self, set: &str) -> Result<Self> {
        let (key, text) = set.split_once('=').ok_or_else(|| anyhow!("--set {set}: expected key.path=value (e.g. rl.frames=20000)"))?;
        let value = parse_yaml::<serde_json::Value>(text, &format!("--set {key}"))?;
        self.with_value(key, value, text).map_err(|e| anyhow!("--set {e}"))
    }

    /// This config with the key `key.path` set to `value` (which must fit
    /// its type); `text` is the value as the user wrote it, for the errors.
    fn with_value(&self, key: &str, value: serde_json::Value, text: &str) -> Result<Self> {
        let mut tree = serde_json::to_value(self)?;
        let mut node = &mut tree;
        for (i, part) in key.split('.').enumerate() {
            let here = key.split('.').take(i).collect::<Vec<_>>().join(".");
            let section = node.as_object_mut().ok_or_else(|| anyhow!("--set {key}: {here} is a value, not a section"))?;
            if !section.contains_key(part) {
                let known: Vec<&str> = section.keys().map(String::as_str).collect();
                return Err(anyhow!("{key}: no key '{part}' in {} (known: {})", if here.is_empty() { "the config" } else { &here }, known.join(", ")));
            }
            node = section.get_mut(part).expect("checked");
        }
        *node = value;
        serde_json::from_value(tree).map_err(|e| anyhow!("{key}={text}: {e}"))
    }

    fn validate(&self) -> Result<()> {
        let e = &self.envs;
        if crate::tasks::find(&e.task).is_none() {
            return Err(anyhow!("envs.task: unknown task '{}'", e.task));
        }
        if e.episodes == 0 {
            return Err(anyhow!("envs.episodes: expected at least 1, got 0"));
        }
        if !(16..=640).contains(&e.size) {
            return Err(anyhow!("envs.size: expected 16..=640 pixels, got {}", e.size));
        }
        if !(e.expert_noise_std >= 0.0 && e.expert_noise_offset >= 0.0) {
            return Err(anyhow!("envs.expert_noise_*: expected non-negative numbers"));
        }
        self.validate_collect()?;
        self.flow.validate()?;
        self.tracker.validate()?;
        self.rl.validate()
    }

    /// Checks the `collect` section (also after command-line overrides).
    pub fn validate_collect(&self) -> Result<()> {
        let c = &self.collect;
        for (key, v) in [("collect.appearance.colour", c.appearance.colour), ("collect.appearance.light", c.appearance.light)] {
            if !(0.0..1.0).contains(&v) {
                return Err(anyhow!("{key}: expected a fraction in 0..1 (0: as authored), got {v}"));
            }
        }
        if !(0.0..=0.1).contains(&c.appearance.camera) {
            return Err(anyhow!("collect.appearance.camera: expected 0..=0.1 metres, got {}", c.appearance.camera));
        }
        for t in &c.tasks {
            if t != "all" && crate::tasks::find(t).is_none() {
                let known: Vec<_> = crate::tasks::registry().iter().map(|t| t.name).collect();
                return Err(anyhow!("collect.tasks: unknown task '{t}' (known: all, {})", known.join(", ")));
            }
        }
        let positive = [
            ("collect.episodes_per_task", c.episodes_per_task),
            ("collect.t", c.t),
            ("collect.grid_h", c.grid_h),
            ("collect.grid_w", c.grid_w),
            ("collect.filters.points", c.filters.points),
            ("collect.workers", c.workers),
        ];
        for (key, v) in positive {
            if v == 0 {
                return Err(anyhow!("{key}: expected at least 1, got 0"));
            }
        }
        if !(16..=640).contains(&c.size) {
            return Err(anyhow!("collect.size: expected 16..=640 pixels, got {}", c.size));
        }
        c.render.validate("collect.render").map_err(|e| anyhow!(e))?;
        if !(c.filters.moving_threshold_480 >= 0.0 && c.filters.area_threshold_480 > 0.0) {
            return Err(anyhow!("collect.filters: thresholds must be non-negative (area positive)"));
        }
        Ok(())
    }
}

/// A config file made from another: `base` (`quickstart`, `paper`, or a
/// config file's path relative to this one) with the keys of `set`
/// (`rl.task: door-close`, ...) changed, as `--set` would change them.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DerivedConfig {
    base: String,
    #[serde(default)]
    set: std::collections::BTreeMap<String, serde_json::Value>,
}

pub use crate::io::parse_yaml;

/// The `pipeline` section: what `genflow pipeline` runs after collect.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    /// Training stages of the flow model (as `train-flow --stage`).
    pub flow_stage: crate::diffusion::Stage,
    /// Evaluation episodes of the final policy.
    pub eval_episodes: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn configs() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs")
    }

    #[test]
    fn every_task_config_loads_and_trains_its_own_task() {
        let dir = configs().join("tasks");
        let mut names: Vec<String> = vec![];
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let task = path.file_stem().unwrap().to_string_lossy().into_owned();
            let cfg = Config::load(Some(&path)).unwrap_or_else(|e| panic!("{}: {e:#}", path.display()));
            assert_eq!(cfg.rl.task, task, "{}", path.display());
            assert_eq!(cfg.collect.tasks, vec![task.clone()], "{}", path.display());
            assert_eq!(cfg.envs.task, task, "{}", path.display());
            let spec = crate::tasks::find(&task).unwrap();
            assert!(spec.robots.contains(&cfg.rl.robot), "{}: {:?} cannot do {task}", path.display(), cfg.rl.robot);
            names.push(task);
        }
        names.sort();
        let mut all: Vec<String> = crate::tasks::registry().iter().map(|t| t.name.to_string()).collect();
        all.sort();
        assert_eq!(names, all, "one config per task");
        // Everything not set is the base's; the tasks' configs keep the paper's
        // learner and the flow model their cells were measured with (no end-point head).
        let pnp = Config::load(Some(&dir.join("pick-n-place.yaml"))).unwrap();
        let quickstart = Config::quickstart();
        assert_eq!(pnp.rl.demo_episodes, 0);
        assert!(!pnp.flow.model.conditioning.end_point && !pnp.flow.model.end_anchor);
        assert_eq!(pnp.flow.model.guidance, 3.0);
        let rl = crate::rl::RlConfig { demo_episodes: quickstart.rl.demo_episodes, ..pnp.rl.clone() };
        let mut flow = pnp.flow.clone();
        flow.model.conditioning.end_point = quickstart.flow.model.conditioning.end_point;
        flow.model.end_anchor = quickstart.flow.model.end_anchor;
        flow.model.guidance = quickstart.flow.model.guidance;
        assert_eq!(Config { envs: quickstart.envs.clone(), rl, flow, ..pnp.clone() }, quickstart);
        assert_eq!(pnp.envs.robot, crate::robots::RobotKind::Ur5);
    }

    #[test]
    fn the_long_pick_n_place_config_changes_only_the_frames_the_schedule_the_expert_episodes_and_the_lift() {
        let long = Config::load(Some(&configs().join("pick-n-place-1m.yaml"))).unwrap();
        let quickstart = Config::quickstart();
        assert_eq!((long.rl.frames, long.rl.demo_episodes, long.rl.eval_every, long.rl.checkpoint_every), (1_000_000, 0, 25_000, 25_000));
        assert_eq!(long.rl.reward_params.subgoal_lift, 0.02, "its one departure from the paper");
        // Nothing else differs from the quickstart: the flow model and the rest of the learner are its own.
        let rl = crate::rl::RlConfig {
            frames: quickstart.rl.frames,
            demo_episodes: quickstart.rl.demo_episodes,
            eval_every: quickstart.rl.eval_every,
            checkpoint_every: quickstart.rl.checkpoint_every,
            reward_params: crate::rl::RewardConfig { subgoal_lift: quickstart.rl.reward_params.subgoal_lift, ..long.rl.reward_params.clone() },
            ..long.rl.clone()
        };
        assert_eq!(Config { rl, ..long.clone() }, quickstart);
    }

    #[test]
    fn a_derived_config_names_its_file_and_key_when_wrong() {
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, text: &str| {
            let p = dir.path().join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let err = |p: &Path| format!("{:#}", Config::load(Some(p)).unwrap_err());
        let e = err(&write("key.yaml", "base: quickstart\nset:\n  rl.framez: 3\n"));
        assert!(e.contains("key.yaml") && e.contains("rl.framez") && e.contains("no key 'framez'"), "{e}");
        let e = err(&write("type.yaml", "base: quickstart\nset:\n  rl.frames: many\n"));
        assert!(e.contains("type.yaml") && e.contains("rl.frames"), "{e}");
        let e = err(&write("missing.yaml", "base: nowhere.yaml\n"));
        assert!(e.contains("missing.yaml") && e.contains("nowhere.yaml"), "{e}");
        write("loop-a.yaml", "base: loop-b.yaml\n");
        let e = err(&write("loop-b.yaml", "base: loop-a.yaml\n"));
        assert!(e.contains("loop-a.yaml") && e.contains("comes back to"), "{e}");
        let e = err(&write("cycle.yaml", "base: cycle.yaml\n"));
        assert!(e.contains("cycle.yaml") && e.contains("comes back to"), "{e}");
        let e = err(&write("extra.yaml", "base: quickstart\nrl: {frames: 3}\n"));
        assert!(e.contains("extra.yaml") && e.contains("rl"), "{e}");
        let e = err(&write("zero.yaml", "base: quickstart\nset:\n  rl.frames: 0\n"));
        assert!(e.contains("rl.frames") && e.contains("at least 1"), "validated after the keys are set: {e}");
        // A chain through a file: the nearer file's keys win.
        write("mid.yaml", "base: quickstart\nset:\n  rl.frames: 1000\n  rl.seed_frames: 500\n");
        let top = Config::load(Some(&write("top.yaml", "base: mid.yaml\nset:\n  rl.frames: 2000\n"))).unwrap();
        assert_eq!((top.rl.frames, top.rl.seed_frames), (2000, 500));
    }
}
