//! Configuration files (`configs/*.yaml`): serde structs that reject unknown
//! keys. Errors name the file, the key and what was expected. The
//! quickstart config is embedded, so commands run without any file.

use anyhow::{anyhow, Context, Result};
use serde::de::DeserializeOwned;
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
            Some(path) => {
                let text = std::fs::read_to_string(path).with_context(|| format!("cannot read config file {}", path.display()))?;
                (parse_yaml(&text, &path.display().to_string())?, path.display().to_string())
            }
        };
        for set in sets {
            cfg = cfg.with_set(set)?;
        }
        cfg.validate().with_context(|| format!("invalid config {name}{}", if sets.is_empty() { String::new() } else { format!(" with --set {}", sets.join(" --set ")) }))?;
        Ok(cfg)
    }

    /// This config with one `key.path=value` override: the key must exist
    /// (`rl.frames`, `collect.robots`, ...), the value is read as YAML
    /// (`0.5`, `true`, `[sphere, ur5]`, `ur5`) and must fit the key's type.
    pub fn with_set(&self, set: &str) -> Result<Self> {
        let (key, text) = set.split_once('=').ok_or_else(|| anyhow!("--set {set}: expected key.path=value (e.g. rl.frames=20000)"))?;
        let mut tree = serde_json::to_value(self)?;
        let mut node = &mut tree;
        for (i, part) in key.split('.').enumerate() {
            let here = key.split('.').take(i).collect::<Vec<_>>().join(".");
            let section = node.as_object_mut().ok_or_else(|| anyhow!("--set {key}: {here} is a value, not a section"))?;
            if !section.contains_key(part) {
                let known: Vec<&str> = section.keys().map(String::as_str).collect();
                return Err(anyhow!("--set {key}: no key '{part}' in {} (known: {})", if here.is_empty() { "the config" } else { &here }, known.join(", ")));
            }
            node = section.get_mut(part).expect("checked");
        }
        *node = parse_yaml::<serde_json::Value>(text, &format!("--set {key}"))?;
        serde_json::from_value(tree).map_err(|e| anyhow!("--set {key}={text}: {e}"))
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

/// Parses YAML into `T`; errors carry the file name and the key path.
pub fn parse_yaml<T: DeserializeOwned>(text: &str, file: &str) -> Result<T> {
    serde_saphyr::from_str::<T>(text).map_err(|e| anyhow!("{file}: {}", e.to_string().trim_start_matches("error: ")))
}

/// The `pipeline` section: what `genflow pipeline` runs after collect.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    /// Training stages of the flow model (as `train-flow --stage`).
    pub flow_stage: crate::diffusion::Stage,
    /// Evaluation episodes of the final policy.
    pub eval_episodes: usize,
}
