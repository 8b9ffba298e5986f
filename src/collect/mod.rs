//! `genflow collect`: scripted-expert rollouts in MuJoCo, turned into
//! object-centric flow and written as a dataset (one `.npz` per episode and
//! a manifest). Workers each own a simulator and a renderer; episode i of
//! (task, robot) depends only on (seed, task, robot, i), so the files are
//! the same whatever the number of workers, and a killed run resumes.

mod episode;

pub use episode::{collect_episode, run_episode, Driver};

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use crate::data::{episode_seed, file_sha256, EpisodeEntry, EpisodeRecord, Manifest, FORMAT_VERSION};
use crate::env::Env;
use crate::flow::FilterConfig;
use crate::robots::RobotKind;
use crate::sim::Renderer;
use crate::tasks::{self, ExpertNoise};
use crate::sim::AuthoredLook;
use crate::tracker::{LearnedTracker, TrackerKind};

/// Which episodes go into the dataset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Keep {
    /// Successful episodes only (the default).
    Success,
    /// Every episode, failed ones flagged by their success array.
    All,
}

/// Who acts in `collect`'s episodes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum CollectPolicy {
    /// The task's scripted expert (with the configured noise).
    #[default]
    Expert,
    /// A trained genflow policy (`policy_checkpoint`), acting greedily.
    Checkpoint,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectConfig {
    /// Task names, or ["all"].
    pub tasks: Vec<String>,
    /// Robots; empty means every robot each task has.
    pub robots: Vec<RobotKind>,
    /// Rollouts per (task, robot). The paper: 1200 per task.
    pub episodes_per_task: usize,
    /// Image size (square), pixels. The paper: 480.
    pub size: usize,
    /// Flow frames T and keypoint grid H x W. The paper: 32 and 32 x 32.
    pub t: usize,
    pub grid_h: usize,
    pub grid_w: usize,
    pub filters: FilterConfig,
    /// Store every k-th RGB frame (0: only the first frame).
    pub frames_every: usize,
    /// Store full-rate oracle tracks (ground truth for the tracker).
    pub store_tracks: bool,
    pub keep: Keep,
    pub workers: usize,
    /// Which tracker makes the flow (the stored `tracks` stay the oracle's: they are the truth).
    pub tracker: TrackerKind,
    /// A train-tracker run, for `tracker: learned`.
    #[serde(default)]
    pub tracker_checkpoint: Option<PathBuf>,
    /// Who acts: the scripted expert, or a trained genflow policy.
    #[serde(default)]
    pub policy: CollectPolicy,
    /// A train-rl run, for `policy: checkpoint` (its task and robot only).
    #[serde(default)]
    pub policy_checkpoint: Option<PathBuf>,
    /// Seeded colour and light changes per episode (appearance randomisation
    /// for tracker training data; zero: the scenes as authored).
    #[serde(default)]
    pub appearance: crate::sim::Appearance,
    /// Render shadows (realistic light; about half the software render speed).
    pub shadows: bool,
    /// Shadow map size, multisamples and reflections (default: the scene's own).
    #[serde(default)]
    pub render: crate::sim::RenderQuality,
}

/// One planned episode.
#[derive(Clone, Debug)]
pub struct Job {
    pub task: &'static str,
    pub robot: RobotKind,
    pub index: usize,
    pub seed: u64,
}

impl Job {
    pub fn name(&self) -> String {
        format!("{}_{}_{:05}", self.task, self.robot, self.index)
    }
}

#[derive(Debug, Default, Serialize)]
pub struct CollectSummary {
    pub out: String,
    /// "task/robot" -> kept and dropped episodes.
    pub kept: BTreeMap<String, usize>,
    pub dropped: BTreeMap<String, usize>,
    /// Episodes done in this run (not counting those resumed from disk).
    pub episodes_run: usize,
    pub episodes_resumed: usize,
    pub frames_rendered: usize,
    pub seconds: f64,
    pub episodes_per_s: f64,
    pub frames_per_s: f64,
}

impl CollectSummary {
    /// A summary of `out` with the kept and dropped episodes of `records` counted.
    fn counting(out: &Path, records: &[EpisodeRecord]) -> Self {
        let mut s = Self { out: out.display().to_string(), ..Default::default() };
        for r in records {
            let key = format!("{}/{}", r.task, r.robot);
            *s.kept.entry(key.clone()).or_default() += r.kept as usize;
            *s.dropped.entry(key).or_default() += !r.kept as usize;
        }
        s
    }
}

/// The (task, robot) pairs a config asks for, in a stable order.
pub fn plan(cfg: &CollectConfig, seed: u64) -> Result<Vec<Job>> {
    let specs: Vec<&'static tasks::TaskSpec> = if cfg.tasks.iter().any(|t| t == "all") {
        tasks::registry().iter().collect()
    } else {
        cfg.tasks.iter().map(|t| crate::env::find_task(t)).collect::<Result<_>>()?
    };
    let mut jobs = Vec::new();
    for spec in specs {
        let robots: Vec<RobotKind> = if cfg.robots.is_empty() {
            spec.robots.to_vec()
        } else {
            spec.robots.iter().copied().filter(|r| cfg.robots.contains(r)).collect()
        };
        for robot in robots {
            for index in 0..cfg.episodes_per_task {
                jobs.push(Job { task: spec.name, robot, index, seed: episode_seed(seed, spec.name, robot.name(), index) });
            }
        }
    }
    if jobs.is_empty() {
        bail!("nothing to collect: no task in {:?} runs on robots {:?}", cfg.tasks, cfg.robots);
    }
    Ok(jobs)
}

/// One part of a collection split across machines: the jobs whose place
/// in the plan is `index` modulo `count` (`collect --shard I/N`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// The whole plan.
    pub const ALL: Self = Self { index: 0, count: 1 };

    /// Reads `I/N` (0 <= I < N).
    pub fn parse(text: &str) -> Result<Self> {
        let bad = || anyhow::anyhow!("--shard {text}: expected I/N with 0 <= I < N, e.g. 0/4");
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }

    fn keeps(&self, place: usize) -> bool {
        place % self.count == self.index
    }
}

#[derive(Clone, Serialize, Deserialize, PartialEq)]
struct RunIdentity {
    seed: u64,
    noise_std: f64,
    noise_offset: f64,
    config: CollectConfig,
    /// Absent for a whole collection (so its `config.json` reads as before).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    shard: Option<Shard>,
}

/// Runs (or resumes) a collection into `out`.
pub fn collect(cfg: &CollectConfig, seed: u64, noise: ExpertNoise, out: &Path, report: &dyn crate::io::Report) -> Result<CollectSummary> {
    collect_shard(cfg, seed, noise, out, Shard::ALL, report)
}

/// Runs (or resumes) one shard of a collection into `out`: the episodes of
/// the whole run whose place in the plan falls to it, byte for byte the
/// same. `merge` joins the shards' folders into the whole run's.
pub fn collect_shard(cfg: &CollectConfig, seed: u64, noise: ExpertNoise, out: &Path, shard: Shard, report: &dyn crate::io::Report) -> Result<CollectSummary> {
    if cfg.tracker == TrackerKind::Learned {
        let Some(dir) = &cfg.tracker_checkpoint else { bail!("--tracker learned needs --tracker-checkpoint runs/NAME (a train-tracker run)") };
        let run = crate::tracker::TrackerRun::open(dir)?;
        if run.state.size != cfg.size {
            bail!("--tracker-checkpoint {}: trained on {} px frames, but collect renders {} px (--size)", dir.display(), run.state.size, cfg.size);
        }
    }
    let jobs: Vec<Job> = plan(cfg, seed)?.into_iter().enumerate().filter(|(i, _)| shard.keeps(*i)).map(|(_, j)| j).collect();
    if jobs.is_empty() {
        bail!("--shard {}/{}: the plan has fewer than {} episodes, so this shard is empty", shard.index, shard.count, shard.index + 1);
    }
    if cfg.policy == CollectPolicy::Checkpoint {
        let Some(dir) = &cfg.policy_checkpoint else { bail!("--policy checkpoint needs --policy-checkpoint runs/NAME (a train-rl run)") };
        let run = crate::rl::read_run_config(dir)?;
        if let Some(j) = jobs.iter().find(|j| j.task != run.rl.task || j.robot != run.rl.robot) {
            bail!("--policy-checkpoint {}: the policy was trained on {} with {}, but collect plans {} with {} (give --tasks {} --robots {})", dir.display(), run.rl.task, run.rl.robot.name(), j.task, j.robot.name(), run.rl.task, run.rl.robot.name());
        }
    }
    let episodes_dir = out.join("episodes");
    // A resumed run must be the same run: same config, same seed. The
    // number of workers is not part of it: the episodes are the same bytes
    // whatever it is.
    let identity = RunIdentity { seed, noise_std: noise.std, noise_offset: noise.offset, config: CollectConfig { workers: 1, ..cfg.clone() }, shard: (shard != Shard::ALL).then_some(shard) };
    let same = |a: &RunIdentity, b: &RunIdentity| RunIdentity { config: CollectConfig { workers: 1, ..a.config.clone() }, ..a.clone() } == *b;
    let run = crate::io::RunDir::open(out, "collect", &identity, same)?;
    run.create(&identity)?;
    std::fs::create_dir_all(&episodes_dir).with_context(|| format!("cannot create {}", episodes_dir.display()))?;

    let done: Vec<Option<EpisodeRecord>> = jobs.iter().map(|j| finished(&episodes_dir, j)).collect();
    let todo: Vec<usize> = (0..jobs.len()).filter(|&i| done[i].is_none()).collect();
    let resumed = jobs.len() - todo.len();
    let bar = report.bar(jobs.len() as u64, "episodes");
    bar.set_position(resumed as u64);
    let records: Mutex<Vec<Option<EpisodeRecord>>> = Mutex::new(done);
    let next = AtomicUsize::new(0);
    let frames = AtomicUsize::new(0);
    let abort = AtomicBool::new(false);
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    let start = Instant::now();
    let workers = cfg.workers.max(1).min(todo.len().max(1));
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                let mut envs: HashMap<(&'static str, RobotKind), (Env, Renderer, AuthoredLook)> = HashMap::new();
                let mut learned: Option<LearnedTracker> = None;
                let mut policy: Option<crate::rl::Policy> = None;
                loop {
                    if abort.load(Ordering::Relaxed) {
                        break;
                    }
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&ji) = todo.get(k) else { break };
                    let job = &jobs[ji];
                    let result = (|| -> Result<EpisodeRecord> {
                        if !envs.contains_key(&(job.task, job.robot)) {
                            let env = Env::new(job.task, job.robot)?;
                            let mut renderer = env.renderer_with(cfg.size, cfg.render)?;
                            renderer.set_shadows(cfg.shadows);
                            let look = AuthoredLook::of(env.world());
                            envs.insert((job.task, job.robot), (env, renderer, look));
                        }
                        if cfg.tracker == TrackerKind::Learned && learned.is_none() {
                            let dir = cfg.tracker_checkpoint.as_ref().expect("checked above");
                            learned = Some(LearnedTracker::open(dir, &crate::nn::device(crate::nn::ComputeDevice::Flex, 0)?)?);
                        }
                        if cfg.policy == CollectPolicy::Checkpoint && policy.is_none() {
                            let dir = cfg.policy_checkpoint.as_ref().expect("checked above");
                            policy = Some(crate::rl::load_policy(dir, crate::nn::ComputeDevice::Flex, None)?);
                        }
                        let (env, renderer, look) = envs.get_mut(&(job.task, job.robot)).expect("inserted above");
                        let randomise = cfg.appearance != crate::sim::Appearance::default();
                        if randomise {
                            look.apply(env.world_mut(), &cfg.appearance, job.seed);
                        }
                        let driver = match policy.as_mut() {
                            Some(p) => {
                                if randomise {
                                    look.apply(p.env.env.world_mut(), &cfg.appearance, job.seed);
                                }
                                Driver::Policy(p)
                            }
                            None => Driver::Expert(noise),
                        };
                        let (record, rendered) = write_episode(env, renderer, job, cfg, driver, learned.as_ref(), &episodes_dir)?;
                        frames.fetch_add(rendered, Ordering::Relaxed);
                        Ok(record)
                    })();
                    match result {
                        Ok(r) => {
                            records.lock().unwrap()[ji] = Some(r);
                            bar.inc(1);
                        }
                        Err(e) => {
                            abort.store(true, Ordering::Relaxed);
                            first_error.lock().unwrap().get_or_insert(e.context(format!("episode {}", job.name())));
                        }
                    }
                }
            });
        }
    });
    bar.finish_and_clear();
    if let Some(e) = first_error.into_inner().unwrap() {
        return Err(e);
    }
    let seconds = start.elapsed().as_secs_f64();
    let records: Vec<EpisodeRecord> = records.into_inner().unwrap().into_iter().map(|r| r.expect("every job has a record")).collect();
    write_manifest(cfg, seed, out, &jobs, &records)?;

    let mut summary = CollectSummary::counting(out, &records);
    summary.episodes_run = todo.len();
    summary.episodes_resumed = resumed;
    summary.frames_rendered = frames.into_inner();
    summary.seconds = seconds;
    summary.episodes_per_s = todo.len() as f64 / seconds.max(1e-9);
    summary.frames_per_s = summary.frames_rendered as f64 / seconds.max(1e-9);
    Ok(summary)
}

fn record_path(dir: &Path, job: &Job) -> PathBuf {
    dir.join(format!("{}.json", job.name()))
}

/// The record of a job finished by an earlier run, if its files are whole.
fn finished(dir: &Path, job: &Job) -> Option<EpisodeRecord> {
    let text = std::fs::read_to_string(record_path(dir, job)).ok()?;
    let r: EpisodeRecord = serde_json::from_str(&text).ok()?;
    if r.seed != job.seed {
        return None;
    }
    if let (Some(file), Some(sha)) = (&r.file, &r.sha256) {
        if file_sha256(&dir.join(file)).ok()? != *sha {
            return None;
        }
    }
    Some(r)
}

fn write_episode(env: &mut Env, renderer: &mut Renderer, job: &Job, cfg: &CollectConfig, driver: Driver, learned: Option<&LearnedTracker>, dir: &Path) -> Result<(EpisodeRecord, usize)> {
    let (mut record, arrays, rendered) = run_episode(Some(env), renderer, job, cfg, driver, learned)?;
    if let Some(arrays) = arrays.filter(|_| record.kept) {
        let file = format!("{}.npz", job.name());
        let path = dir.join(&file);
        arrays.save(&path)?;
        record.sha256 = Some(file_sha256(&path)?);
        record.file = Some(file);
    }
    crate::io::write_atomic(record_path(dir, job), serde_json::to_string_pretty(&record)?.as_bytes())?;
    Ok((record, rendered))
}

/// The collect config as a manifest records it: without `workers`, which
/// changes how fast a dataset is made, not what it holds (the manifest is
/// the same bytes for any worker count, sharded or not).
fn recorded_config(cfg: &CollectConfig) -> Result<serde_json::Value> {
    let mut v = serde_json::to_value(cfg)?;
    if let Some(o) = v.as_object_mut() {
        o.remove("workers");
    }
    Ok(v)
}

fn write_manifest(cfg: &CollectConfig, seed: u64, out: &Path, jobs: &[Job], records: &[EpisodeRecord]) -> Result<()> {
    let mut counts: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    let mut episodes = Vec::new();
    let mut cameras = Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    for (job, r) in jobs.iter().zip(records) {
        let c = counts.entry(format!("{}/{}", r.task, r.robot)).or_default();
        if r.kept { c.0 += 1 } else { c.1 += 1 }
        let spec = crate::env::find_task(job.task)?;
        if let (Some(file), Some(sha)) = (&r.file, &r.sha256) {
            episodes.push(EpisodeEntry {
                file: format!("episodes/{file}"),
                task: r.task.clone(),
                robot: r.robot.clone(),
                index: r.index,
                seed: r.seed,
                success: r.success,
                length: r.length,
                points_passed: r.points_passed,
                text: spec.description.to_string(),
                domain: spec.domain.name().to_string(),
                sha256: sha.clone(),
            });
        }
        if seen.insert((job.task, job.robot)) {
            let env = Env::new(job.task, job.robot)?;
            let cam = env.camera(cfg.size, cfg.size);
            cameras.push(crate::data::CameraEntry {
                task: job.task.into(),
                robot: job.robot.name().into(),
                name: env.task().camera().into(),
                intrinsics: cam.intrinsics.matrix(),
                extrinsics: cam.extrinsics_opencv(),
            });
        }
    }
    let mut tasks: Vec<String> = jobs.iter().map(|j| j.task.to_string()).collect();
    tasks.dedup();
    let mut robots: Vec<String> = jobs.iter().map(|j| j.robot.name().to_string()).collect();
    robots.sort();
    robots.dedup();
    let m = Manifest {
        format_version: FORMAT_VERSION,
        generator: format!("genflow {}", env!("CARGO_PKG_VERSION")),
        tasks,
        robots,
        counts,
        size: cfg.size,
        t: cfg.t,
        h: cfg.grid_h,
        w: cfg.grid_w,
        points: cfg.filters.points,
        seed,
        cameras,
        config: recorded_config(cfg)?,
        episodes,
    };
    m.save(out)
}

/// Joins the folders of `collect --shard I/N` runs (all N of them, of one
/// config, seed and noise) into `out`: the episode files are copied and
/// checked against their sha256, and the manifest is written as the whole
/// run writes it, so `out` equals an unsharded collection.
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<CollectSummary> {
    let start = Instant::now();
    let mut identities = Vec::new();
    for dir in inputs {
        let id: RunIdentity = crate::io::read_run_config(dir, "collect")?;
        identities.push(id);
    }
    let Some(first) = identities.first().cloned() else { bail!("data merge: give the shard folders to merge") };
    let whole = RunIdentity { shard: None, ..first.clone() };
    for (dir, id) in inputs.iter().zip(&identities) {
        if (RunIdentity { shard: None, ..id.clone() }) != whole {
            bail!("{}: collected with another config, seed or expert noise than {}", dir.display(), inputs[0].display());
        }
    }
    let count = first.shard.map_or(1, |s| s.count);
    let mut have: Vec<Option<&Path>> = vec![None; count];
    for (dir, id) in inputs.iter().zip(&identities) {
        let s = id.shard.unwrap_or(Shard::ALL);
        if s.count != count {
            bail!("{}: shard {}/{}, but {} is one of {count}", dir.display(), s.index, s.count, inputs[0].display());
        }
        if let Some(other) = have[s.index].replace(dir) {
            bail!("{} and {} are both shard {}/{count}", other.display(), dir.display(), s.index);
        }
    }
    if let Some(i) = have.iter().position(Option::is_none) {
        bail!("data merge: shard {i}/{count} is missing (give all {count} shard folders)");
    }
    let cfg = &whole.config;
    let jobs = plan(cfg, whole.seed)?;
    let out_episodes = out.join("episodes");
    if std::fs::read_dir(out).is_ok_and(|mut d| d.next().is_some()) {
        bail!("--out {} is not empty; merge into a new folder", out.display());
    }
    let mut records = Vec::with_capacity(jobs.len());
    let mut staged = Vec::new();
    for (place, job) in jobs.iter().enumerate() {
        let dir = have[place % count].expect("checked").join("episodes");
        let record = finished(&dir, job).with_context(|| format!("{}: episode {} is missing or damaged (finish that shard first)", dir.display(), job.name()))?;
        staged.push((dir, job.name(), record.file.clone()));
        records.push(record);
    }
    std::fs::create_dir_all(&out_episodes).with_context(|| format!("cannot create {}", out_episodes.display()))?;
    for (dir, name, file) in &staged {
        for f in std::iter::once(format!("{name}.json")).chain(file.clone()) {
            let bytes = std::fs::read(dir.join(&f)).with_context(|| format!("cannot read {}", dir.join(&f).display()))?;
            crate::io::write_atomic(out_episodes.join(&f), &bytes)?;
        }
    }
    crate::io::write_atomic(out.join(crate::io::CONFIG_FILE), serde_json::to_string_pretty(&whole)?.as_bytes())?;
    write_manifest(cfg, whole.seed, out, &jobs, &records)?;
    let mut summary = CollectSummary::counting(out, &records);
    summary.episodes_resumed = records.len();
    summary.seconds = start.elapsed().as_secs_f64();
    Ok(summary)
}
