//! DrQ-v2's learner for vector observations on the CPU, on `nn::dense`:
//! the same networks, targets, losses, noise draws and Adam as the burn
//! learner in `agent.rs` (a test compares the two update for update), with
//! each product, gradient and optimiser step written once instead of built
//! as a graph per update. The weights live here; `to_modules` and
//! `from_modules` convert them to the burn modules the checkpoints are
//! written from, so the files are the burn learner's.

use anyhow::{bail, Context, Result};
use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Tensor, TensorData};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::collections::BTreeMap;
use std::path::Path;

use super::agent::{AgentConfig, UpdateMetrics};
use super::replay::{Batch, Obs};
use crate::nn::dense::{relu_backward, relu_in_place, tanh_backward, tanh_in_place, Adam, LayerNorm, Linear, NormCache};

const ACTION_EPS: f32 = 1e-6;
/// burn's `LayerNormConfig` default.
const NORM_EPSILON: f32 = 1e-5;

/// Linear -> LayerNorm -> Tanh.
#[derive(Clone, Debug, PartialEq)]
struct Trunk {
    linear: Linear,
    norm: LayerNorm,
}

struct TrunkCache {
    norm: NormCache,
    out: Vec<f32>,
}

impl Trunk {
    fn forward(&self, x: &[f32], rows: usize) -> (Vec<f32>, TrunkCache) {
        let z = self.linear.forward(x, rows);
        let (mut out, norm) = self.norm.forward(&z);
        tanh_in_place(&mut out);
        (out.clone(), TrunkCache { norm, out })
    }

    /// Gradients of the weights only (the trunk's input is an observation).
    fn backward(&self, x: &[f32], rows: usize, cache: &TrunkCache, mut d_out: Vec<f32>, grad: &mut Trunk) {
        tanh_backward(&cache.out, &mut d_out);
        let dz = self.norm.backward(&cache.norm, &d_out, &mut grad.norm);
        self.linear.backward(x, &dz, rows, &mut grad.linear, false);
    }

    fn named<'a>(&'a self, prefix: &str, out: &mut Vec<(String, &'a Vec<f32>)>) {
        let [w, b] = self.linear.tensors();
        let [g, be] = self.norm.tensors();
        out.extend([(format!("{prefix}linear.weight"), w), (format!("{prefix}linear.bias"), b), (format!("{prefix}norm.gamma"), g), (format!("{prefix}norm.beta"), be)]);
    }

    fn tensors_mut(&mut self) -> Vec<&mut Vec<f32>> {
        let Trunk { linear, norm } = self;
        linear.tensors_mut().into_iter().chain(norm.tensors_mut()).collect()
    }
}

/// Linear -> ReLU -> Linear -> ReLU -> Linear.
#[derive(Clone, Debug, PartialEq)]
struct Mlp {
    layers: Vec<Linear>,
}

/// Each layer's input (the first is the MLP's), and the output.
struct MlpCache {
    inputs: Vec<Vec<f32>>,
}

impl Mlp {
    fn forward(&self, x: Vec<f32>, rows: usize) -> (Vec<f32>, MlpCache) {
        let last = self.layers.len() - 1;
        let mut inputs = Vec::with_capacity(self.layers.len());
        let mut h = x;
        for (i, l) in self.layers.iter().enumerate() {
            let mut y = l.forward(&h, rows);
            if i < last {
                relu_in_place(&mut y);
            }
            inputs.push(h);
            h = y;
        }
        (h, MlpCache { inputs })
    }

    /// dL/d(input); the weights' gradients go to `grad` when given.
    fn backward(&self, rows: usize, cache: &MlpCache, d_out: Vec<f32>, mut grad: Option<&mut Mlp>) -> Vec<f32> {
        let mut d = d_out;
        for i in (0..self.layers.len()).rev() {
            let l = &self.layers[i];
            let x = &cache.inputs[i];
            let dx = match grad.as_deref_mut() {
                Some(g) => l.backward(x, &d, rows, &mut g.layers[i], true).expect("dx"),
                None => {
                    let mut dx = vec![0.0; rows * l.d_in];
                    crate::nn::dense::matmul(&mut dx, &d, &l.weight, rows, l.d_out, l.d_in, false, true, false);
                    dx
                }
            };
            d = dx;
            if i > 0 {
                // The input of layer i is relu(output of layer i - 1).
                relu_backward(&cache.inputs[i], &mut d);
            }
        }
        d
    }

    fn named<'a>(&'a self, prefix: &str, out: &mut Vec<(String, &'a Vec<f32>)>) {
        for (i, l) in self.layers.iter().enumerate() {
            let [w, b] = l.tensors();
            out.extend([(format!("{prefix}layers.{i}.weight"), w), (format!("{prefix}layers.{i}.bias"), b)]);
        }
    }

    fn tensors_mut(&mut self) -> Vec<&mut Vec<f32>> {
        self.layers.iter_mut().flat_map(|l| l.tensors_mut()).collect()
    }
}

/// The deterministic actor: tanh of the policy MLP on the trunk.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseActor {
    trunk: Trunk,
    policy: Mlp,
}

struct ActorCache {
    trunk: TrunkCache,
    policy: MlpCache,
    mu: Vec<f32>,
}

impl DenseActor {
    /// The mean actions for `rows` observations (already normalised).
    pub fn act(&self, obs: &[f32], rows: usize) -> Vec<f32> {
        self.forward(obs, rows).0
    }

    fn forward(&self, x: &[f32], rows: usize) -> (Vec<f32>, ActorCache) {
        let (f, trunk) = self.trunk.forward(x, rows);
        let (mut mu, policy) = self.policy.forward(f, rows);
        tanh_in_place(&mut mu);
        (mu.clone(), ActorCache { trunk, policy, mu })
    }

    fn backward(&self, x: &[f32], rows: usize, cache: &ActorCache, mut d_mu: Vec<f32>, grad: &mut DenseActor) {
        tanh_backward(&cache.mu, &mut d_mu);
        let df = self.policy.backward(rows, &cache.policy, d_mu, Some(&mut grad.policy));
        self.trunk.backward(x, rows, &cache.trunk, df, &mut grad.trunk);
    }

    /// burn's parameter paths (`trunk.linear.weight`, `policy.layers.0.bias`, ...) and values.
    pub fn named(&self) -> Vec<(String, &Vec<f32>)> {
        let mut out = Vec::new();
        self.trunk.named("trunk.", &mut out);
        self.policy.named("policy.", &mut out);
        out
    }

    fn tensors_mut(&mut self) -> Vec<&mut Vec<f32>> {
        let DenseActor { trunk, policy } = self;
        trunk.tensors_mut().into_iter().chain(policy.tensors_mut()).collect()
    }
}

/// Twin Q-functions on a shared trunk.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseCritic {
    trunk: Trunk,
    q1: Mlp,
    q2: Mlp,
}

struct CriticCache {
    trunk: TrunkCache,
    q1: MlpCache,
    q2: MlpCache,
}

impl DenseCritic {
    fn forward(&self, x: &[f32], action: &[f32], rows: usize) -> (Vec<f32>, Vec<f32>, CriticCache) {
        let (f, trunk) = self.trunk.forward(x, rows);
        let (fd, ad) = (f.len() / rows, action.len() / rows);
        let mut h = Vec::with_capacity(rows * (fd + ad));
        for (fr, ar) in f.chunks_exact(fd).zip(action.chunks_exact(ad)) {
            h.extend_from_slice(fr);
            h.extend_from_slice(ar);
        }
        // The twins are independent: one per core.
        let h2 = h.clone();
        let ((q1, c1), (q2, c2)) = rayon::join(|| self.q1.forward(h, rows), || self.q2.forward(h2, rows));
        (q1, q2, CriticCache { trunk, q1: c1, q2: c2 })
    }

    fn feature_dim(&self) -> usize {
        self.trunk.norm.gamma.len()
    }

    /// Gradients of every weight from dL/dQ1 and dL/dQ2.
    fn backward(&self, x: &[f32], rows: usize, cache: &CriticCache, dq1: Vec<f32>, dq2: Vec<f32>, grad: &mut DenseCritic) {
        let (g1, g2) = (&mut grad.q1, &mut grad.q2);
        let (h1, h2) = rayon::join(|| self.q1.backward(rows, &cache.q1, dq1, Some(g1)), || self.q2.backward(rows, &cache.q2, dq2, Some(g2)));
        let (fd, hd) = (self.feature_dim(), h1.len() / rows);
        let mut df = Vec::with_capacity(rows * fd);
        for (a, b) in h1.chunks_exact(hd).zip(h2.chunks_exact(hd)) {
            df.extend(a[..fd].iter().zip(&b[..fd]).map(|(a, b)| a + b));
        }
        self.trunk.backward(x, rows, &cache.trunk, df, &mut grad.trunk);
    }

    /// dL/d(action) from dL/dQ1 and dL/dQ2, the weights left alone.
    fn action_gradient(&self, rows: usize, cache: &CriticCache, dq1: Vec<f32>, dq2: Vec<f32>) -> Vec<f32> {
        let (h1, h2) = rayon::join(|| self.q1.backward(rows, &cache.q1, dq1, None), || self.q2.backward(rows, &cache.q2, dq2, None));
        let (fd, hd) = (self.feature_dim(), h1.len() / rows);
        let mut da = Vec::with_capacity(rows * (hd - fd));
        for (a, b) in h1.chunks_exact(hd).zip(h2.chunks_exact(hd)) {
            da.extend(a[fd..].iter().zip(&b[fd..]).map(|(a, b)| a + b));
        }
        da
    }

    /// burn's parameter paths (`trunk.norm.gamma`, `q1.layers.2.weight`, ...) and values.
    pub fn named(&self) -> Vec<(String, &Vec<f32>)> {
        let mut out = Vec::new();
        self.trunk.named("trunk.", &mut out);
        self.q1.named("q1.", &mut out);
        self.q2.named("q2.", &mut out);
        out
    }

    fn tensors_mut(&mut self) -> Vec<&mut Vec<f32>> {
        let DenseCritic { trunk, q1, q2 } = self;
        trunk.tensors_mut().into_iter().chain(q1.tensors_mut()).chain(q2.tensors_mut()).collect()
    }

    /// This network moved `tau` of the way to `online`, as burn's `soft_update` computes it.
    fn soft_update(&mut self, online: &DenseCritic, tau: f64) {
        let (keep, take) = ((1.0 - tau) as f32, tau as f32);
        let online: Vec<&Vec<f32>> = online.named().into_iter().map(|(_, t)| t).collect();
        for (t, o) in self.tensors_mut().into_iter().zip(online) {
            t.iter_mut().zip(o).for_each(|(t, o)| *t = *t * keep + *o * take);
        }
    }
}

fn zeroed<T: Clone>(net: &T, tensors_mut: fn(&mut T) -> Vec<&mut Vec<f32>>) -> T {
    let mut z = net.clone();
    for t in tensors_mut(&mut z) {
        t.fill(0.0);
    }
    z
}

/// One network's Adam: the step count and the two moments, shaped like the network.
#[derive(Clone, Debug, PartialEq)]
struct Optim<T> {
    adam: Adam,
    m1: T,
    m2: T,
}

/// The learner's networks and optimisers.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseLearner {
    pub actor: DenseActor,
    pub critic: DenseCritic,
    pub target: DenseCritic,
    actor_opt: Optim<DenseActor>,
    critic_opt: Optim<DenseCritic>,
    lr: f32,
    critic_tau: f64,
    std_clip: f64,
    action_dim: usize,
}

/// Every float parameter of a burn module by its path (`trunk.linear.weight`).
pub fn module_params<M: Module>(m: &M) -> BTreeMap<String, Vec<f32>> {
    struct Reader {
        path: Vec<String>,
        out: BTreeMap<String, Vec<f32>>,
    }
    impl ModuleVisitor for Reader {
        fn enter_module(&mut self, name: &str, _container: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let v = param.val().into_data().convert::<f32>().try_into_vec::<f32>().expect("f32 weights");
            self.out.insert(self.path.join("."), v);
        }
    }
    let mut r = Reader { path: Vec::new(), out: BTreeMap::new() };
    m.visit(&mut r);
    r.out
}

/// `m` with every float parameter replaced by `values[path]` (same shape; ids kept).
pub fn with_module_params<M: Module>(m: M, values: &BTreeMap<String, &Vec<f32>>) -> Result<M> {
    struct Writer<'a> {
        path: Vec<String>,
        values: &'a BTreeMap<String, &'a Vec<f32>>,
        missing: Vec<String>,
    }
    impl ModuleMapper for Writer<'_> {
        fn enter_module(&mut self, name: &str, _container: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container: &str) {
            self.path.pop();
        }
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let path = self.path.join(".");
            let shape = param.val().dims();
            match self.values.get(&path) {
                Some(v) if shape.iter().product::<usize>() == v.len() => param.map(|t| {
                    let (dev, requires) = (t.device(), t.is_require_grad());
                    Tensor::from_data(TensorData::new(v.to_vec(), shape), &dev).set_require_grad(requires)
                }),
                Some(v) => {
                    self.missing.push(format!("{path} ({} values for the shape {shape:?})", v.len()));
                    param
                }
                None => {
                    self.missing.push(path);
                    param
                }
            }
        }
    }
    let mut w = Writer { path: Vec::new(), values, missing: Vec::new() };
    let m = m.map(&mut w);
    if !w.missing.is_empty() {
        bail!("no matching values for the parameters {}", w.missing.join(", "));
    }
    Ok(m)
}

fn linear(p: &BTreeMap<String, Vec<f32>>, name: &str, d_in: usize, d_out: usize) -> Result<Linear> {
    let get = |k: &str| p.get(&format!("{name}.{k}")).cloned().with_context(|| format!("no parameter {name}.{k}"));
    let (weight, bias) = (get("weight")?, get("bias")?);
    if weight.len() != d_in * d_out || bias.len() != d_out {
        bail!("{name}: {} weights and {} biases for a {d_in} x {d_out} layer", weight.len(), bias.len());
    }
    Ok(Linear { d_in, d_out, weight, bias })
}

fn trunk(p: &BTreeMap<String, Vec<f32>>, prefix: &str, d_in: usize, feature: usize) -> Result<Trunk> {
    let get = |k: &str| p.get(&format!("{prefix}norm.{k}")).cloned().with_context(|| format!("no parameter {prefix}norm.{k}"));
    Ok(Trunk { linear: linear(p, &format!("{prefix}linear"), d_in, feature)?, norm: LayerNorm { gamma: get("gamma")?, beta: get("beta")?, epsilon: NORM_EPSILON } })
}

fn mlp(p: &BTreeMap<String, Vec<f32>>, prefix: &str, d_in: usize, hidden: usize, d_out: usize) -> Result<Mlp> {
    Ok(Mlp { layers: vec![linear(p, &format!("{prefix}layers.0"), d_in, hidden)?, linear(p, &format!("{prefix}layers.1"), hidden, hidden)?, linear(p, &format!("{prefix}layers.2"), hidden, d_out)?] })
}

impl DenseActor {
    /// From a burn `Actor`'s parameters (`module_params`).
    pub fn from_params(p: &BTreeMap<String, Vec<f32>>, cfg: &AgentConfig) -> Result<Self> {
        Ok(Self { trunk: trunk(p, "trunk.", cfg.obs_dim, cfg.feature_dim)?, policy: mlp(p, "policy.", cfg.feature_dim, cfg.hidden_dim, cfg.action_dim)? })
    }
}

impl DenseCritic {
    /// From a burn `Critic`'s parameters, their paths after `prefix`.
    pub fn from_params(p: &BTreeMap<String, Vec<f32>>, prefix: &str, cfg: &AgentConfig) -> Result<Self> {
        let q_in = cfg.feature_dim + cfg.action_dim;
        Ok(Self {
            trunk: trunk(p, &format!("{prefix}trunk."), cfg.obs_dim, cfg.feature_dim)?,
            q1: mlp(p, &format!("{prefix}q1."), q_in, cfg.hidden_dim, 1)?,
            q2: mlp(p, &format!("{prefix}q2."), q_in, cfg.hidden_dim, 1)?,
        })
    }
}

fn optim<T: Clone>(net: &T, tensors_mut: fn(&mut T) -> Vec<&mut Vec<f32>>) -> Optim<T> {
    Optim { adam: Adam::default(), m1: zeroed(net, tensors_mut), m2: zeroed(net, tensors_mut) }
}

/// `len` draws of clip(N(0, std), -c, c), the noise of one `sample_clipped`,
/// in burn's order.
fn clipped_noise(len: usize, std: f64, clip: f64, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let n = Normal::new(0.0, std.max(1e-8)).expect("a positive std");
    (0..len).map(|_| n.sample(rng).clamp(-clip, clip) as f32).collect()
}

/// mu + the drawn noise, clamped inside (-1, 1).
fn sample_clipped(mu: &[f32], noise: &[f32]) -> Vec<f32> {
    debug_assert_eq!(mu.len(), noise.len());
    mu.iter()
        .zip(noise)
        .map(|(&m, &e)| {
            let x = m + e;
            // burn's straight-through clamp: x + (clamp(x) - x).
            x + (x.clamp(-1.0 + ACTION_EPS, 1.0 - ACTION_EPS) - x)
        })
        .collect()
}

/// The random numbers of one update, drawn before it runs (so that it can
/// run on another thread while the caller's stream goes on): the target
/// action's noise, then the actor loss's, in the order the update uses them.
#[derive(Clone, Debug)]
pub struct UpdateNoise {
    target: Vec<f32>,
    actor: Vec<f32>,
}

fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| x as f64).sum::<f64>() / v.len().max(1) as f64
}

impl DenseLearner {
    pub fn new(actor: DenseActor, critic: DenseCritic, target: DenseCritic, cfg: &AgentConfig) -> Self {
        Self {
            actor_opt: optim(&actor, DenseActor::tensors_mut),
            critic_opt: optim(&critic, DenseCritic::tensors_mut),
            actor,
            critic,
            target,
            lr: cfg.lr as f32,
            critic_tau: cfg.critic_tau,
            std_clip: cfg.std_clip,
            action_dim: cfg.action_dim,
        }
    }

    /// The actor's mean actions for `rows` observations (already normalised).
    pub fn act(&self, obs: &[f32], rows: usize) -> Vec<f32> {
        self.actor.act(obs, rows)
    }

    /// One update of the critic, the actor and the target from normalised observations.
    pub fn update(&mut self, batch: &Batch, obs: &[f32], next_obs: &[f32], std: f64, rng: &mut ChaCha8Rng) -> UpdateMetrics {
        let noise = self.draw_noise(batch.size, std, rng);
        self.update_with(batch, obs, next_obs, &noise)
    }

    /// The noise an update of `rows` transitions at exploration `std` uses.
    pub fn draw_noise(&self, rows: usize, std: f64, rng: &mut ChaCha8Rng) -> UpdateNoise {
        let target = clipped_noise(rows * self.action_dim, std, self.std_clip, rng);
        let actor = clipped_noise(rows * self.action_dim, std, self.std_clip, rng);
        UpdateNoise { target, actor }
    }

    /// `update` with its random numbers drawn beforehand.
    pub fn update_with(&mut self, batch: &Batch, obs: &[f32], next_obs: &[f32], noise: &UpdateNoise) -> UpdateMetrics {
        let b = batch.size;
        // The n-step TD target of the target critic at the actor's noisy next action.
        let next_mu = self.act(next_obs, b);
        let next_action = sample_clipped(&next_mu, &noise.target);
        let (t1, t2, _) = self.target.forward(next_obs, &next_action, b);
        let target_v: Vec<f32> = t1.iter().zip(&t2).map(|(a, b)| a.min(*b)).collect();
        let y: Vec<f32> = (0..b).map(|i| batch.reward[i] + batch.discount[i] * target_v[i]).collect();
        // The critic step.
        let (q1, q2, cache) = self.critic.forward(obs, &batch.action, b);
        let loss = |q: &[f32]| q.iter().zip(&y).map(|(q, y)| ((q - y) * (q - y)) as f64).sum::<f64>() / b as f64;
        let critic_loss = loss(&q1) + loss(&q2);
        let grad_of = |q: &[f32]| q.iter().zip(&y).map(|(q, y)| 2.0 * (q - y) / b as f32).collect::<Vec<f32>>();
        let mut grad = zeroed(&self.critic, DenseCritic::tensors_mut);
        self.critic.backward(obs, b, &cache, grad_of(&q1), grad_of(&q2), &mut grad);
        let o = &mut self.critic_opt;
        o.adam.step(self.lr, self.critic.tensors_mut(), grad.named().into_iter().map(|(_, t)| t).collect(), o.m1.tensors_mut(), o.m2.tensors_mut());
        let metrics = UpdateMetrics { critic_loss, q: mean(&q1), target_q: mean(&target_v), ..Default::default() };
        // The actor step through min(Q1, Q2) of the updated critic.
        let (mu, actor_cache) = self.actor.forward(obs, b);
        let a = sample_clipped(&mu, &noise.actor);
        let (q1, q2, cache) = self.critic.forward(obs, &a, b);
        let actor_loss = -q1.iter().zip(&q2).map(|(a, b)| a.min(*b) as f64).sum::<f64>() / b as f64;
        let step = -1.0 / b as f32;
        let dq1: Vec<f32> = q1.iter().zip(&q2).map(|(a, b)| if a < b { step } else { 0.0 }).collect();
        let dq2: Vec<f32> = q1.iter().zip(&q2).map(|(a, b)| if a < b { 0.0 } else { step }).collect();
        // The clamp is straight-through: d(action)/d(mu) = 1.
        let d_mu = self.critic.action_gradient(b, &cache, dq1, dq2);
        debug_assert_eq!(d_mu.len(), b * self.action_dim);
        let mut grad = zeroed(&self.actor, DenseActor::tensors_mut);
        self.actor.backward(obs, b, &actor_cache, d_mu, &mut grad);
        let o = &mut self.actor_opt;
        o.adam.step(self.lr, self.actor.tensors_mut(), grad.named().into_iter().map(|(_, t)| t).collect(), o.m1.tensors_mut(), o.m2.tensors_mut());
        self.target.soft_update(&self.critic, self.critic_tau);
        let batch_reward = mean(&batch.reward);
        UpdateMetrics { actor_loss, batch_reward, ..metrics }
    }

    /// Whether every weight is finite.
    pub fn is_finite(&self) -> bool {
        self.actor.named().iter().chain(self.critic.named().iter()).all(|(_, t)| t.iter().all(|v| v.is_finite()))
    }

    /// Adam's state of both networks as SafeTensors (moments by parameter path, the step counts in the metadata).
    pub fn save_optimizers(&self, path: &Path) -> Result<()> {
        let mut tensors: Vec<(String, safetensors::Dtype, Vec<u8>, usize)> = Vec::new();
        let mut add = |prefix: &str, named: Vec<(String, &Vec<f32>)>| {
            for (name, t) in named {
                tensors.push((format!("{prefix}.{name}"), safetensors::Dtype::F32, t.iter().flat_map(|v| v.to_le_bytes()).collect(), t.len()));
            }
        };
        add("actor.m1", self.actor_opt.m1.named());
        add("actor.m2", self.actor_opt.m2.named());
        add("critic.m1", self.critic_opt.m1.named());
        add("critic.m2", self.critic_opt.m2.named());
        for (name, steps) in [("actor.steps", self.actor_opt.adam.time), ("critic.steps", self.critic_opt.adam.time)] {
            tensors.push((name.to_string(), safetensors::Dtype::U64, steps.to_le_bytes().to_vec(), 1));
        }
        let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
            .iter()
            .map(|(n, dtype, bytes, len)| Ok((n.clone(), safetensors::tensor::TensorView::new(*dtype, vec![*len], bytes)?)))
            .collect::<Result<_, safetensors::SafeTensorError>>()
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        // No metadata map: its order is a hash map's, and the bytes must not change from run to run.
        let bytes = safetensors::tensor::serialize(views, None).map_err(|e| anyhow::anyhow!("cannot serialise {}: {e}", path.display()))?;
        crate::io::write_atomic(path, &bytes)
    }

    /// Reads what `save_optimizers` wrote.
    pub fn load_optimizers(&mut self, path: &Path) -> Result<()> {
        let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
        let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| anyhow::anyhow!("{}: not an optimiser state ({e})", path.display()))?;
        let steps = |key: &str| -> Result<u64> {
            let v = st.tensor(key).map_err(|_| anyhow::anyhow!("{}: no tensor {key}", path.display()))?;
            match (v.dtype(), v.data()) {
                (safetensors::Dtype::U64, &[a, b, c, d, e, f, g, h]) => Ok(u64::from_le_bytes([a, b, c, d, e, f, g, h])),
                _ => bail!("{}: {key} is not one u64 step count", path.display()),
            }
        };
        let read = |prefix: &str, tensors: Vec<&mut Vec<f32>>, names: Vec<String>| -> Result<()> {
            for (t, name) in tensors.into_iter().zip(names) {
                let key = format!("{prefix}.{name}");
                let v = st.tensor(&key).map_err(|_| anyhow::anyhow!("{}: no tensor {key}", path.display()))?;
                if v.dtype() != safetensors::Dtype::F32 || v.data().len() != 4 * t.len() {
                    bail!("{}: {key} has {} bytes of {:?}, expected {} f32", path.display(), v.data().len(), v.dtype(), t.len());
                }
                for (x, b) in t.iter_mut().zip(v.data().chunks_exact(4)) {
                    *x = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                }
            }
            Ok(())
        };
        let actor_names: Vec<String> = self.actor.named().into_iter().map(|(n, _)| n).collect();
        let critic_names: Vec<String> = self.critic.named().into_iter().map(|(n, _)| n).collect();
        let (ao, co) = (&mut self.actor_opt, &mut self.critic_opt);
        read("actor.m1", ao.m1.tensors_mut(), actor_names.clone())?;
        read("actor.m2", ao.m2.tensors_mut(), actor_names)?;
        read("critic.m1", co.m1.tensors_mut(), critic_names.clone())?;
        read("critic.m2", co.m2.tensors_mut(), critic_names)?;
        ao.adam.time = steps("actor.steps")?;
        co.adam.time = steps("critic.steps")?;
        Ok(())
    }
}

/// The vector observations of a batch, normalised when `norm` is set.
pub fn batch_obs(obs: &Obs, norm: Option<&super::obs_norm::ObsNorm>) -> Vec<f32> {
    match obs {
        Obs::Vector(v) => {
            let mut v = v.clone();
            if let Some(n) = norm {
                n.apply(&mut v);
            }
            v
        }
        Obs::Pixels(_) => panic!("the dense learner takes vector observations"),
    }
}
