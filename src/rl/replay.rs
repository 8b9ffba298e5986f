//! The replay buffer: whole episodes, oldest dropped beyond the capacity
//! (in transitions), n-step sampling. Vector observations are stored as f32,
//! pixel observations compactly as u8. An episode that ends at the time
//! limit bootstraps every n-step target from the observation it lands on;
//! one that ends in a terminal state (`rl.end_on_failure`) does not
//! bootstrap from its last observation. Demonstrations (`rl.demo_episodes`)
//! are a second store, never dropped, that a set share of each batch comes
//! from.

use anyhow::{bail, Result};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;
use std::path::Path;

use crate::io::{Npz, NpzReader};

/// One observation: a vector, or an image (C x H x W bytes).
#[derive(Clone, Debug, PartialEq)]
pub enum Obs {
    Vector(Vec<f32>),
    Pixels(Vec<u8>),
}

impl Obs {
    pub fn len(&self) -> usize {
        match self {
            Obs::Vector(v) => v.len(),
            Obs::Pixels(p) => p.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// An episode being recorded, then stored: observations 0..=steps, and
/// the action and reward of each step.
#[derive(Clone, Debug, Default)]
pub struct Episode {
    obs_f32: Vec<f32>,
    obs_u8: Vec<u8>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    steps: usize,
    /// Its last observation is a terminal state (no value beyond it).
    terminal: bool,
}

impl Episode {
    pub fn new(first: &Obs) -> Self {
        let mut e = Episode::default();
        e.push_obs(first);
        e
    }
    fn push_obs(&mut self, o: &Obs) {
        match o {
            Obs::Vector(v) => self.obs_f32.extend_from_slice(v),
            Obs::Pixels(p) => self.obs_u8.extend_from_slice(p),
        }
    }
    /// Records one step: its action, its reward and the observation after it.
    pub fn push(&mut self, action: &[f32], reward: f32, next: &Obs) {
        self.actions.extend_from_slice(action);
        self.rewards.push(reward);
        self.push_obs(next);
        self.steps += 1;
    }
    pub fn steps(&self) -> usize {
        self.steps
    }
    /// Marks the last observation pushed as a terminal state.
    pub fn end_in_terminal(&mut self) {
        self.terminal = true;
    }
}

/// The episode and step of transition `g` of a store whose episodes start
/// at the cumulative transition counts `offsets`.
fn locate(offsets: &[usize], g: usize) -> (usize, usize) {
    let i = offsets.partition_point(|&o| o <= g) - 1;
    (i, g - offsets[i])
}

/// A sampled batch, row-major.
#[derive(Clone, Debug)]
pub struct Batch {
    pub obs: Obs,
    pub action: Vec<f32>,
    /// n-step discounted reward sum.
    pub reward: Vec<f32>,
    /// gamma^k of the bootstrap, k the steps summed.
    pub discount: Vec<f32>,
    pub next_obs: Obs,
    pub size: usize,
}

pub struct Replay {
    pub obs_dim: usize,
    pub pixels: bool,
    pub action_dim: usize,
    capacity: usize,
    episodes: VecDeque<Episode>,
    transitions: usize,
    /// Cumulative transitions, rebuilt after each change.
    offsets: Vec<usize>,
    /// The demonstrations, kept whole beyond the capacity.
    demos: Vec<Episode>,
    demo_offsets: Vec<usize>,
    demo_transitions: usize,
    /// The share of a batch drawn from `demos` (while there are any).
    demo_batch: f64,
}

impl Replay {
    pub fn new(obs_dim: usize, pixels: bool, action_dim: usize, capacity: usize) -> Self {
        Self { obs_dim, pixels, action_dim, capacity, episodes: VecDeque::new(), transitions: 0, offsets: Vec::new(), demos: Vec::new(), demo_offsets: Vec::new(), demo_transitions: 0, demo_batch: 0.5 }
    }

    /// Sets the share of each batch drawn from the demonstrations.
    pub fn with_demo_batch(mut self, share: f64) -> Self {
        self.demo_batch = share;
        self
    }

    /// Keeps `e` as a demonstration.
    pub fn add_demo(&mut self, e: Episode) {
        if e.steps == 0 {
            return;
        }
        self.demo_offsets.push(self.demo_transitions);
        self.demo_transitions += e.steps;
        self.demos.push(e);
    }

    /// The demonstrations kept: episodes and transitions.
    pub fn demos(&self) -> (usize, usize) {
        (self.demos.len(), self.demo_transitions)
    }

    pub fn len(&self) -> usize {
        self.transitions
    }
    pub fn is_empty(&self) -> bool {
        self.transitions == 0
    }
    pub fn episodes(&self) -> usize {
        self.episodes.len()
    }

    pub fn add(&mut self, e: Episode) {
        if e.steps == 0 {
            return;
        }
        self.transitions += e.steps;
        self.episodes.push_back(e);
        while self.transitions > self.capacity && self.episodes.len() > 1 {
            let old = self.episodes.pop_front().expect("non-empty");
            self.transitions -= old.steps;
        }
        self.offsets.clear();
        let mut acc = 0;
        for e in &self.episodes {
            self.offsets.push(acc);
            acc += e.steps;
        }
    }

    fn obs_of(&self, e: &Episode, t: usize, f: &mut Vec<f32>, u: &mut Vec<u8>) {
        let d = self.obs_dim;
        if self.pixels {
            u.extend_from_slice(&e.obs_u8[t * d..(t + 1) * d]);
        } else {
            f.extend_from_slice(&e.obs_f32[t * d..(t + 1) * d]);
        }
    }

    /// Every stored vector observation, the demonstrations' first, then
    /// the policy's episodes oldest first (none for pixels).
    pub fn vector_obs(&self) -> impl Iterator<Item = &[f32]> + '_ {
        let d = self.obs_dim.max(1);
        self.demos.iter().chain(self.episodes.iter()).flat_map(move |e| e.obs_f32.chunks(d))
    }

    /// `size` transitions with n-step returns: the demonstrations' share
    /// (rounded; none without demonstrations) first, drawn uniformly from
    /// them, the rest uniformly from the policy's episodes.
    pub fn sample(&self, size: usize, nstep: usize, gamma: f64, rng: &mut ChaCha8Rng) -> Batch {
        assert!(self.transitions > 0, "sampling an empty replay buffer");
        let from_demos = if self.demos.is_empty() { 0 } else { (self.demo_batch * size as f64).round() as usize };
        let (mut of, mut ou, mut nf, mut nu) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut action = Vec::with_capacity(size * self.action_dim);
        let (mut reward, mut discount) = (Vec::with_capacity(size), Vec::with_capacity(size));
        for row in 0..size {
            let (e, t) = if row < from_demos {
                let (i, t) = locate(&self.demo_offsets, rng.random_range(0..self.demo_transitions));
                (&self.demos[i], t)
            } else {
                let (i, t) = locate(&self.offsets, rng.random_range(0..self.transitions));
                (&self.episodes[i], t)
            };
            let k = nstep.min(e.steps - t);
            let (mut r, mut disc) = (0.0, 1.0);
            for j in 0..k {
                r += disc * e.rewards[t + j] as f64;
                disc *= gamma;
            }
            if e.terminal && t + k == e.steps {
                disc = 0.0;
            }
            self.obs_of(e, t, &mut of, &mut ou);
            self.obs_of(e, t + k, &mut nf, &mut nu);
            action.extend_from_slice(&e.actions[t * self.action_dim..(t + 1) * self.action_dim]);
            reward.push(r as f32);
            discount.push(disc as f32);
        }
        let wrap = |f: Vec<f32>, u: Vec<u8>| if self.pixels { Obs::Pixels(u) } else { Obs::Vector(f) };
        Batch { obs: wrap(of, ou), action, reward, discount, next_obs: wrap(nf, nu), size }
    }

    /// Writes the buffer to `path` (.npz, atomically): the policy's
    /// episodes under `steps`, `actions`, `rewards`, `obs` (and `terminal`),
    /// the demonstrations, when there are any, under the same names with
    /// `demo_` before them.
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut npz = Npz::new();
        self.put(&mut npz, "", self.episodes.iter());
        // Only when there are some, so that runs without keep their bytes.
        if !self.demos.is_empty() {
            self.put(&mut npz, "demo_", self.demos.iter());
        }
        npz.save(path)
    }

    fn put<'a>(&self, npz: &mut Npz, prefix: &str, episodes: impl Iterator<Item = &'a Episode> + Clone) {
        let key = |k: &str| format!("{prefix}{k}");
        let steps: Vec<i64> = episodes.clone().map(|e| e.steps as i64).collect();
        let transitions = steps.iter().sum::<i64>() as usize;
        let n_obs = transitions + steps.len();
        let count = steps.len();
        npz.i64(&key("steps"), &[count], steps);
        // `dims` second, where files from before the demonstrations have it.
        if prefix.is_empty() {
            npz.i64("dims", &[2], vec![self.obs_dim as i64, self.action_dim as i64]);
        }
        npz.f32(&key("actions"), &[transitions, self.action_dim], episodes.clone().flat_map(|e| e.actions.iter().copied()).collect())
            .f32(&key("rewards"), &[transitions], episodes.clone().flat_map(|e| e.rewards.iter().copied()).collect());
        // Only when some episode has one, so runs without terminal states keep their bytes.
        if episodes.clone().any(|e| e.terminal) {
            npz.bool(&key("terminal"), &[count], episodes.clone().map(|e| e.terminal).collect());
        }
        if self.pixels {
            npz.u8(&key("obs"), &[n_obs, self.obs_dim], episodes.flat_map(|e| e.obs_u8.iter().copied()).collect());
        } else {
            npz.f32(&key("obs"), &[n_obs, self.obs_dim], episodes.flat_map(|e| e.obs_f32.iter().copied()).collect());
        }
    }

    /// Reads a buffer written by `save` into this (empty) one.
    pub fn load(&mut self, path: &Path) -> Result<()> {
        let mut r = NpzReader::open(path)?;
        let dims = r.f64_shaped("dims", &[2])?;
        if dims != [self.obs_dim as f64, self.action_dim as f64] {
            bail!("{}: replay of observations {} and actions {}, this run has {} and {}", path.display(), dims[0], dims[1], self.obs_dim, self.action_dim);
        }
        for e in self.take(&mut r, "")? {
            self.add(e);
        }
        if r.has("demo_steps") {
            for e in self.take(&mut r, "demo_")? {
                self.add_demo(e);
            }
        }
        Ok(())
    }

    fn take(&self, r: &mut NpzReader, prefix: &str) -> Result<Vec<Episode>> {
        let key = |k: &str| format!("{prefix}{k}");
        let steps: Vec<usize> = r.f64(&key("steps"))?.0.into_iter().map(|s| s as usize).collect();
        let total: usize = steps.iter().sum();
        let actions = r.f64_shaped(&key("actions"), &[total, self.action_dim])?;
        let rewards = r.f64_shaped(&key("rewards"), &[total])?;
        let obs = r.f64_shaped(&key("obs"), &[total + steps.len(), self.obs_dim])?;
        let terminal: Vec<bool> = if r.has(&key("terminal")) {
            r.f64_shaped(&key("terminal"), &[steps.len()])?.into_iter().map(|v| v != 0.0).collect()
        } else {
            vec![false; steps.len()]
        };
        let (mut a, mut o) = (0, 0);
        let mut out = Vec::with_capacity(steps.len());
        for (s, terminal) in steps.into_iter().zip(terminal) {
            let d = self.obs_dim;
            let obs_slice = &obs[o * d..(o + s + 1) * d];
            let mut e = Episode {
                actions: actions[a * self.action_dim..(a + s) * self.action_dim].iter().map(|&v| v as f32).collect(),
                rewards: rewards[a..a + s].iter().map(|&v| v as f32).collect(),
                steps: s,
                terminal,
                ..Default::default()
            };
            if self.pixels {
                e.obs_u8 = obs_slice.iter().map(|&v| v as u8).collect();
            } else {
                e.obs_f32 = obs_slice.iter().map(|&v| v as f32).collect();
            }
            out.push(e);
            a += s;
            o += s + 1;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn episode(start: f32, steps: usize) -> Episode {
        let mut e = Episode::new(&Obs::Vector(vec![start]));
        for t in 0..steps {
            e.push(&[t as f32], 1.0, &Obs::Vector(vec![start + t as f32 + 1.0]));
        }
        e
    }

    #[test]
    fn nstep_sums_and_bootstraps_within_the_episode() {
        let mut r = Replay::new(1, false, 1, 1000);
        r.add(episode(0.0, 5));
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let b = r.sample(200, 3, 0.5, &mut rng);
        let (Obs::Vector(o), Obs::Vector(n)) = (&b.obs, &b.next_obs) else { panic!() };
        for i in 0..b.size {
            let t = o[i] as usize;
            let k = 3.min(5 - t);
            assert_eq!(n[i] as usize, t + k, "next obs is k steps on");
            assert_eq!(b.action[i] as usize, t);
            let expected: f64 = (0..k).map(|j| 0.5f64.powi(j as i32)).sum();
            assert!((b.reward[i] as f64 - expected).abs() < 1e-6);
            assert!((b.discount[i] as f64 - 0.5f64.powi(k as i32)).abs() < 1e-6);
        }
    }

    /// `r` saved to `replay.npz` in a fresh temporary folder (kept while the
    /// returned guard lives), and read back into a replay of one-dimensional
    /// observations.
    fn saved_and_loaded(r: &Replay, capacity: usize) -> (tempfile::TempDir, std::path::PathBuf, Replay) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("replay.npz");
        r.save(&path).unwrap();
        let mut back = Replay::new(1, false, 1, capacity);
        back.load(&path).unwrap();
        (dir, path, back)
    }

    #[test]
    fn a_terminal_episode_does_not_bootstrap_from_its_last_observation() {
        let mut r = Replay::new(1, false, 1, 1000);
        let mut e = episode(0.0, 5);
        e.end_in_terminal();
        r.add(e);
        r.add(episode(100.0, 5));
        let (_dir, _, back) = saved_and_loaded(&r, 1000);
        for replay in [&r, &back] {
            let b = replay.sample(400, 3, 0.5, &mut ChaCha8Rng::seed_from_u64(1));
            let (Obs::Vector(o), Obs::Vector(n)) = (&b.obs, &b.next_obs) else { panic!() };
            let (mut cut, mut kept) = (0, 0);
            for i in 0..b.size {
                let (start, end) = if o[i] < 100.0 { (0.0, 5.0) } else { (100.0, 105.0) };
                let k = (n[i] - o[i]) as i32;
                if start == 0.0 && n[i] == end {
                    assert_eq!(b.discount[i], 0.0, "a target that lands on the terminal state has no bootstrap");
                    cut += 1;
                } else {
                    assert!((b.discount[i] as f64 - 0.5f64.powi(k)).abs() < 1e-6, "the time limit and the inside still bootstrap");
                    kept += (n[i] == end) as usize;
                }
            }
            assert!(cut > 0 && kept > 0, "both kinds of ending were sampled: {cut} {kept}");
        }
    }

    #[test]
    fn capacity_drops_the_oldest_and_save_load_round_trips() {
        let mut r = Replay::new(1, false, 1, 10);
        for i in 0..4 {
            r.add(episode(100.0 * i as f32, 4));
        }
        assert_eq!((r.episodes(), r.len()), (2, 8), "the oldest episodes went");
        let (_dir, path, back) = saved_and_loaded(&r, 10);
        let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(3));
        let (x, y) = (r.sample(50, 3, 0.9, &mut a), back.sample(50, 3, 0.9, &mut b));
        assert_eq!((x.obs, x.next_obs, x.action, x.reward), (y.obs, y.next_obs, y.action, y.reward));
        let mut wrong = Replay::new(2, false, 1, 10);
        let err = wrong.load(&path).unwrap_err().to_string();
        assert!(err.contains("replay.npz") && err.contains("observations"), "{err}");
    }

    #[test]
    fn demonstrations_fill_their_share_of_each_batch_and_are_never_dropped() {
        let mut r = Replay::new(1, false, 1, 8).with_demo_batch(0.25);
        r.add_demo(episode(1000.0, 4));
        for i in 0..4 {
            r.add(episode(100.0 * i as f32, 4));
        }
        assert_eq!((r.episodes(), r.len(), r.demos()), (2, 8, (1, 4)), "the capacity drops the policy's episodes only");
        let (_dir, _, back) = saved_and_loaded(&r, 8);
        assert_eq!(back.demos(), (1, 4));
        let back = back.with_demo_batch(0.25);
        for replay in [&r, &back] {
            let b = replay.sample(64, 3, 0.9, &mut ChaCha8Rng::seed_from_u64(5));
            let Obs::Vector(o) = &b.obs else { panic!() };
            let demo_rows: Vec<bool> = o.iter().map(|&v| v >= 1000.0).collect();
            assert_eq!(demo_rows, (0..64).map(|i| i < 16).collect::<Vec<_>>(), "the first quarter from the demonstrations, the rest from the policy's episodes");
        }
        // Without demonstrations the share is void: every row from the policy's episodes.
        let mut plain = Replay::new(1, false, 1, 8).with_demo_batch(0.25);
        plain.add(episode(0.0, 4));
        let b = plain.sample(16, 3, 0.9, &mut ChaCha8Rng::seed_from_u64(5));
        assert!(matches!(&b.obs, Obs::Vector(o) if o.iter().all(|&v| v < 1000.0)));
    }
}
