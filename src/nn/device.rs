//! The compute device behind `--device flex|wgpu`: burn's pure-Rust CPU
//! backend (`flex`, the default and what CI uses) or its GPU backend
//! (`wgpu`, only in builds with genflow's `wgpu` feature).

use anyhow::Result;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ComputeDevice {
    #[default]
    Flex,
    Wgpu,
}

/// The burn device for `kind`, seeded with `seed` (same seed, same
/// initial weights and random draws on the CPU).
pub fn device(kind: ComputeDevice, seed: u64) -> Result<Device> {
    let device = match kind {
        ComputeDevice::Flex => Device::flex(),
        #[cfg(feature = "wgpu")]
        ComputeDevice::Wgpu => Device::wgpu(Default::default()),
        #[cfg(not(feature = "wgpu"))]
        ComputeDevice::Wgpu => anyhow::bail!("--device wgpu needs a build with the GPU backend: cargo build --release --features wgpu"),
    };
    device.seed(seed);
    Ok(device)
}

/// For unit tests: the CPU device seeded with `seed`, with a guard that
/// keeps other unit tests (run on parallel threads in one process, sharing
/// burn's one flex device and its generator) from drawing from it until the
/// guard drops. Without it a test that checks same seed, same weights fails
/// at random.
#[cfg(test)]
pub(crate) fn seeded_for_test(seed: u64) -> (std::sync::MutexGuard<'static, ()>, Device) {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let guard = LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    (guard, device(ComputeDevice::Flex, seed).unwrap())
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};
    use burn::optim::{AdamConfig, GradientsParams};
    use burn::tensor::Tensor;

    /// A few real Adam steps of a linear regression on flex: the loss
    /// falls, and the same seed gives the same weights.
    fn fit(seed: u64) -> (f32, f32, Vec<f32>) {
        let (_seeded, device) = seeded_for_test(seed);
        let device = device.autodiff();
        let mut model: Linear = LinearConfig::new(3, 1).init(&device);
        let mut opt = AdamConfig::new().init();
        let x = Tensor::<2>::from_data([[1.0f32, 0.0, 2.0], [0.5, -1.0, 0.0], [0.0, 1.0, 1.0], [2.0, 2.0, -1.0]], &device);
        let y = Tensor::<2>::from_data([[3.0f32], [-0.5], [2.0], [1.0]], &device);
        let loss_of = |m: &Linear| (m.forward(x.clone()) - y.clone()).powi_scalar(2).mean();
        let first = loss_of(&model).into_scalar::<f32>();
        for _ in 0..100 {
            let loss = loss_of(&model);
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = opt.step(0.05, model, grads);
        }
        let last = loss_of(&model).into_scalar::<f32>();
        let w = model.weight.val().into_data().try_to_vec::<f32>().unwrap();
        (first, last, w)
    }

    #[test]
    fn flex_trains_and_is_deterministic() {
        let (first, last, w) = fit(3);
        assert!(last < first * 0.2, "loss {first} -> {last}");
        assert_eq!(fit(3).2, w, "same seed, same weights");
    }

    #[cfg(not(feature = "wgpu"))]
    #[test]
    fn wgpu_without_the_feature_says_how_to_get_it() {
        let err = device(ComputeDevice::Wgpu, 0).unwrap_err().to_string();
        assert!(err.contains("--features wgpu"), "{err}");
    }
}
