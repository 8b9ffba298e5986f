//! Optimiser state on disk, so that a resumed run continues with the same
//! Adam moments as one that was never stopped.
//!
//! burn keys an optimiser's state by `ParamId`, and a fresh module draws
//! random ids, so a state saved by one process matches nothing in the
//! next. [`with_stable_ids`] gives every parameter an id derived from a
//! prefix and its path in the module instead; loading weights keeps those
//! ids, and the saved state finds its parameters again. The state file is
//! burn's burnpack record with its tensors in name order (burn writes them
//! in hash-map order), so the same state always gives the same bytes.

use anyhow::{anyhow, Context, Result};
use burn::module::{Module, ModuleMapper, Param, ParamId};
use burn::optim::ModuleOptimizer;
use burn::store::burn_pack::{Reader, Writer};
use burn::tensor::{Bool, Bytes, Int, Tensor};
use std::path::Path;

/// `module` with every parameter's id a hash of `prefix` and its path
/// (`prefix/field.sub.weight`): the same in every process.
pub fn with_stable_ids<M: Module>(module: M, prefix: &str) -> M {
    struct Ids<'a> {
        prefix: &'a str,
        path: Vec<String>,
    }
    impl Ids<'_> {
        fn id(&self) -> ParamId {
            // FNV-1a over "prefix/path".
            let text = format!("{}/{}", self.prefix, self.path.join("."));
            let hash = text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3));
            ParamId::from(hash)
        }
    }
    impl ModuleMapper for Ids<'_> {
        fn enter_module(&mut self, name: &str, _container: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container: &str) {
            self.path.pop();
        }
        fn map_float<const D: usize>(&mut self, mut param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            param.id = self.id();
            param
        }
        fn map_int<const D: usize>(&mut self, mut param: Param<Tensor<D, Int>>) -> Param<Tensor<D, Int>> {
            param.id = self.id();
            param
        }
        fn map_bool<const D: usize>(&mut self, mut param: Param<Tensor<D, Bool>>) -> Param<Tensor<D, Bool>> {
            param.id = self.id();
            param
        }
    }
    module.map(&mut Ids { prefix, path: Vec::new() })
}

/// Writes `opt`'s state to `path` atomically, tensors in name order.
pub fn save_optimizer(opt: &ModuleOptimizer, path: &Path) -> Result<()> {
    let bytes = opt.into_bytes().map_err(|e| anyhow!("cannot serialise the optimiser state for {}: {e:?}", path.display()))?;
    crate::io::write_atomic(path, &canonical(bytes).with_context(|| format!("cannot write {}", path.display()))?)
}

/// `opt` with the state that `save_optimizer` wrote to `path`.
pub fn load_optimizer(opt: ModuleOptimizer, path: &Path) -> Result<ModuleOptimizer> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read the optimiser state {}", path.display()))?;
    opt.from_bytes(Bytes::from_bytes_vec(bytes)).map_err(|e| anyhow!("{}: not an optimiser state ({e:?})", path.display()))
}

fn canonical(bytes: Bytes) -> Result<Vec<u8>> {
    let reader = Reader::from_bytes(bytes).map_err(|e| anyhow!("{e}"))?;
    let (scalars, metadata) = (reader.scalars().clone(), reader.metadata().clone());
    let mut tensors = reader.into_tensors().map_err(|e| anyhow!("{e}"))?;
    tensors.sort_by(|a, b| a.name.cmp(&b.name));
    let mut writer = Writer::new(tensors);
    for (k, v) in &scalars {
        writer = writer.with_scalar(k, *v);
    }
    for (k, v) in &metadata {
        writer = writer.with_metadata(k, v);
    }
    Ok(writer.into_bytes().map_err(|e| anyhow!("{e}"))?.to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};
    use burn::optim::{AdamConfig, GradientsParams};
    use burn::tensor::TensorData;

    fn step(m: Linear, opt: &mut ModuleOptimizer, x: f32) -> Linear {
        let dev = m.weight.val().device();
        let input = Tensor::<2>::from_data(TensorData::new(vec![x, 1.0 - x, 0.5], [1, 3]), &dev);
        let loss = m.forward(input).powi_scalar(2).mean();
        let grads = GradientsParams::from_grads(loss.backward(), &m);
        opt.step(1e-2, m, grads)
    }

    /// Two optimiser steps in one go equal one step, a save and load into
    /// a fresh module and optimiser (as a new process would make), and a second.
    #[test]
    fn a_saved_state_continues_exactly_and_saves_to_the_same_bytes() {
        let dev = crate::nn::device(crate::nn::ComputeDevice::Flex, 3).unwrap().autodiff();
        let fresh = || with_stable_ids::<Linear>(LinearConfig::new(3, 2).init(&dev), "net");
        let dir = std::env::temp_dir().join(format!("genflow-optim-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();

        let mut opt: ModuleOptimizer = AdamConfig::new().init();
        let start = fresh();
        crate::nn::save_module(&start, &dir.join("w0.safetensors")).unwrap();
        let one = step(start, &mut opt, 0.3);
        save_optimizer(&opt, &dir.join("opt.bpk")).unwrap();
        crate::nn::save_module(&one, &dir.join("w1.safetensors")).unwrap();
        let straight = step(one, &mut opt, 0.9);

        let mut back = fresh();
        crate::nn::load_module(&mut back, &dir.join("w1.safetensors")).unwrap();
        let mut opt2 = load_optimizer(AdamConfig::new().init(), &dir.join("opt.bpk")).unwrap();
        let resumed = step(back, &mut opt2, 0.9);
        assert_eq!(straight.weight.val().into_data(), resumed.weight.val().into_data(), "the resumed Adam step differs");

        // Without the moments the step differs: the test can tell.
        let mut cold = fresh();
        crate::nn::load_module(&mut cold, &dir.join("w1.safetensors")).unwrap();
        let cold = step(cold, &mut AdamConfig::new().init(), 0.9);
        assert_ne!(straight.weight.val().into_data(), cold.weight.val().into_data());

        let files: Vec<Vec<u8>> = (0..4)
            .map(|i| {
                let p = dir.join(format!("o{i}.bpk"));
                save_optimizer(&opt2, &p).unwrap();
                std::fs::read(&p).unwrap()
            })
            .collect();
        assert!(files.iter().all(|f| f == &files[0]), "one optimiser state saved to different bytes");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
