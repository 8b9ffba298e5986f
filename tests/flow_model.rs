//! The flow model on tiny configs: sampler shapes, the motion modules and
//! LoRA at initialisation, what the motion stage may change, learning on a
//! fixed batch, and checkpoints that give the same samples.

use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Distribution, Tensor};
use genflow::diffusion::{end_point, normalise_flow, AutoencoderConfig, Condition, ConditionPart, ConditioningConfig, Denoiser, FlowModelConfig, LatentSpace, Prediction, Reconstruction, Sampling, Scheduler, UNetConfig, Upsample};
use genflow::nn::{device, ComputeDevice};
use std::collections::BTreeMap;

fn tiny() -> FlowModelConfig {
    FlowModelConfig {
        autoencoder: AutoencoderConfig { channels: 4, levels: 2, latent_channels: 4, kl_weight: 1e-6, reconstruction: Reconstruction::L2, upsample: Upsample::Nearest, out_norm: false },
        unet: UNetConfig { channels: 16, multipliers: vec![1, 2], heads: 2, motion_heads: 2, lora_rank: 2, lora_alpha: 2.0 },
        conditioning: ConditioningConfig { dim: 16, vocab: 64, max_words: 6, patch: 8, keypoint_stride: 2, image_stem: 1, end_point: false },
        ddim_steps: 3,
        guidance: 2.0,
        fill_static: true,
        prediction: Prediction::Epsilon,
        centre_latents: false,
        samples: 1,
        end_anchor: false,
    }
}

/// The tests here share burn's one flex device and its generator: each holds
/// this lock, so that no other test draws between a seed and its draws.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

fn space() -> LatentSpace {
    LatentSpace { scale: 1.0, mean: None }
}

fn condition() -> Condition {
    let size = 16;
    Condition {
        text: "Put the red mug onto the green plate.".into(),
        image: (0..size * size * 3).map(|i| (i * 7 % 251) as u8).collect(),
        size,
        keypoints: (0..64).map(|i| [(i % 8) as f32 * 2.0 + 1.0, (i / 8) as f32 * 2.0 + 1.0]).collect(),
    }
}

fn params(m: &impl ModuleSnapshot) -> BTreeMap<String, Vec<u8>> {
    m.collect(None, None, false).into_iter().map(|t| (t.name.clone(), t.to_bytes().unwrap().to_vec())).collect()
}

#[test]
fn the_sampler_gives_a_flow_of_the_asked_shape_and_repeats_with_its_seed() {
    let _serial = serial();
    let dev = device(ComputeDevice::Flex, 0).unwrap();
    let cfg = tiny();
    let ae = cfg.init_autoencoder(&dev);
    let den = cfg.init_denoiser(16, &dev);
    let one = Sampling::of(&cfg);
    let flow = den.generate(&ae, &condition(), [5, 8, 8], &space(), &one, 9, &dev);
    assert_eq!(flow.shape(), [3, 5, 8, 8]);
    assert!(flow.data.iter().all(|x| x.is_finite()));
    assert_eq!(flow, den.generate(&ae, &condition(), [5, 8, 8], &space(), &one, 9, &dev), "same seed, same flow");
    assert_ne!(flow, den.generate(&ae, &condition(), [5, 8, 8], &space(), &one, 10, &dev));
    assert_eq!(Scheduler::stable_diffusion().ddim_timesteps(3).len(), 3);
    // Averaged draws, each target kind, and a condition left out: each a flow of its own.
    let averaged = den.generate(&ae, &condition(), [5, 8, 8], &space(), &Sampling { samples: 3, ..one }, 9, &dev);
    assert_eq!(averaged.shape(), [3, 5, 8, 8]);
    assert_ne!(averaged, flow);
    assert_eq!(averaged, den.generate(&ae, &condition(), [5, 8, 8], &space(), &Sampling { samples: 3, ..one }, 9, &dev));
    for p in [Prediction::Sample, Prediction::V] {
        let f = den.generate(&ae, &condition(), [5, 8, 8], &space(), &Sampling { prediction: p, ..one }, 9, &dev);
        assert!(f.data.iter().all(|x| x.is_finite()) && f != flow, "{p:?}");
    }
    for part in [ConditionPart::Text, ConditionPart::Image, ConditionPart::Keypoints] {
        assert_ne!(den.generate(&ae, &condition(), [5, 8, 8], &space(), &Sampling { drop: Some(part), ..one }, 9, &dev), flow, "{part:?} left out");
    }
}

/// A guidance scale of 1 runs the conditional model alone; it must give the
/// flow that the guided sampler gives at a scale next to 1, and another
/// scale must give another flow.
#[test]
fn guidance_one_samples_the_conditional_model_alone() {
    let _serial = serial();
    let dev = device(ComputeDevice::Flex, 2).unwrap();
    let cfg = tiny();
    let ae = cfg.init_autoencoder(&dev);
    let den = cfg.init_denoiser(16, &dev);
    let at = |g: f32| den.generate(&ae, &condition(), [5, 8, 8], &space(), &Sampling { guidance: g, ..Sampling::of(&cfg) }, 9, &dev);
    let alone = at(1.0);
    let guided = at(1.0 + f32::EPSILON);
    let largest = alone.data.iter().zip(&guided.data).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(largest < 1e-3, "conditional-only and guided at ~1 differ by {largest}");
    assert_ne!(at(2.0), alone);
}

/// With centred latents, the latent the sampler ends on is moved by the
/// training mean before decoding: a mean of zero changes nothing, another
/// mean moves the flow.
#[test]
fn a_centred_latent_space_adds_its_mean_before_decoding() {
    let _serial = serial();
    let dev = device(ComputeDevice::Flex, 4).unwrap();
    let cfg = tiny();
    let ae = cfg.init_autoencoder(&dev);
    let den = cfg.init_denoiser(16, &dev);
    let one = Sampling::of(&cfg);
    let plain = den.generate(&ae, &condition(), [5, 8, 8], &space(), &one, 3, &dev);
    let zero = LatentSpace { scale: 1.0, mean: Some(vec![0.0; 5 * 4 * 2 * 2]) };
    assert_eq!(den.generate(&ae, &condition(), [5, 8, 8], &zero, &one, 3, &dev), plain);
    let shifted = LatentSpace { scale: 1.0, mean: Some((0..5 * 4 * 2 * 2).map(|i| (i % 7) as f32 * 0.3).collect()) };
    assert_ne!(den.generate(&ae, &condition(), [5, 8, 8], &shifted, &one, 3, &dev), plain);
}

#[test]
fn fresh_motion_modules_leave_the_spatial_unet_unchanged() {
    let _serial = serial();
    let dev = device(ComputeDevice::Flex, 1).unwrap();
    let cfg = tiny();
    let den = cfg.init_denoiser(16, &dev);
    let x = Tensor::<5>::random([2, 3, 4, 2, 2], Distribution::Normal(0.0, 1.0), &dev);
    let ctx = Tensor::<3>::random([2, 7, 16], Distribution::Normal(0.0, 1.0), &dev);
    let with = den.unet.forward(x.clone(), &[10, 500], ctx.clone(), true);
    let without = den.unet.forward(x, &[10, 500], ctx, false);
    let diff: f32 = (with - without).abs().max().into_scalar();
    assert_eq!(diff, 0.0);
}

fn denoiser_loss(den: &Denoiser, dev: &burn::tensor::Device, motion: bool) -> Tensor<1> {
    dev.seed(3);
    let z = Tensor::<5>::random([2, 3, 4, 2, 2], Distribution::Normal(0.0, 1.0), dev);
    let noise = Tensor::<5>::random([2, 3, 4, 2, 2], Distribution::Normal(0.0, 1.0), dev);
    let s = Scheduler::stable_diffusion();
    let x_t = s.add_noise(z, noise.clone(), &[100, 700]);
    let c = condition();
    let ctx = den.context(&[&c, &c], 8, dev);
    (den.unet.forward(x_t, &[100, 700], ctx, motion) - noise).powi_scalar(2).mean()
}

#[test]
fn the_motion_stage_changes_only_motion_modules_and_lora() {
    let _serial = serial();
    let dev = device(ComputeDevice::Flex, 2).unwrap().autodiff();
    let cfg = tiny();
    let mut den = cfg.init_denoiser(16, &dev);
    den.unet = den.unet.freeze_spatial();
    den.conditioning = den.conditioning.no_grad();
    let before = params(&den);
    let mut opt = AdamWConfig::new().init();
    for _ in 0..3 {
        let loss = denoiser_loss(&den, &dev, true);
        let grads = GradientsParams::from_grads(loss.backward(), &den);
        den = opt.step(1e-2, den, grads);
    }
    let after = params(&den);
    let changed: Vec<&String> = before.keys().filter(|k| before[*k] != after[*k]).collect();
    assert!(!changed.is_empty());
    for name in &changed {
        assert!(name.contains("motion") || name.contains(".down.") || name.contains(".up.weight") || name.ends_with("up.weight"), "a frozen parameter changed: {name}");
    }
    assert!(changed.iter().any(|n| n.contains("motion")), "motion modules learn");
    assert!(changed.iter().any(|n| !n.contains("motion")), "LoRA adapters learn: {changed:?}");
}

#[test]
fn a_few_denoiser_steps_on_a_fixed_batch_lower_the_loss() {
    let _serial = serial();
    let dev = device(ComputeDevice::Flex, 3).unwrap().autodiff();
    let mut den = tiny().init_denoiser(16, &dev);
    let mut opt = AdamWConfig::new().init();
    let first: f32 = denoiser_loss(&den, &dev, false).into_scalar();
    let mut last = first;
    for _ in 0..20 {
        let loss = denoiser_loss(&den, &dev, false);
        last = loss.clone().into_scalar();
        let grads = GradientsParams::from_grads(loss.backward(), &den);
        den = opt.step(3e-3, den, grads);
    }
    assert!(last < first * 0.8, "loss {first} -> {last}");
}

#[test]
fn a_saved_and_loaded_checkpoint_gives_the_same_samples() {
    let _serial = serial();
    let dev = device(ComputeDevice::Flex, 4).unwrap();
    let cfg = tiny();
    let ae = cfg.init_autoencoder(&dev);
    let den = cfg.init_denoiser(16, &dev);
    let dir = std::env::temp_dir().join(format!("genflow-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (pa, pd) = (dir.join("ae.safetensors"), dir.join("den.safetensors"));
    ae.save_into(&mut SafetensorsStore::from_file(&pa)).unwrap();
    den.save_into(&mut SafetensorsStore::from_file(&pd)).unwrap();
    let dev2 = device(ComputeDevice::Flex, 99).unwrap();
    let mut ae2 = cfg.init_autoencoder(&dev2);
    let mut den2 = cfg.init_denoiser(16, &dev2);
    ae2.load_from(&mut SafetensorsStore::from_file(&pa)).unwrap();
    den2.load_from(&mut SafetensorsStore::from_file(&pd)).unwrap();
    let a = den.generate(&ae, &condition(), [4, 8, 8], &space(), &Sampling::of(&cfg), 5, &dev);
    let b = den2.generate(&ae2, &condition(), [4, 8, 8], &space(), &Sampling::of(&cfg), 5, &dev2);
    assert_eq!(a, b);
    std::fs::remove_dir_all(&dir).ok();
}

/// The end-point head on images of one bright square each, trained on the
/// square's centre: the soft-argmax learns to find it at any position.
#[test]
fn the_end_point_head_learns_to_find_an_object() {
    let _serial = serial();
    let dev = device(ComputeDevice::Flex, 5).unwrap().autodiff();
    let mut cfg = tiny();
    cfg.conditioning.end_point = true;
    let size = 32;
    let mut den = cfg.init_denoiser(size, &dev);
    // Squares of 6 px at 12 positions, centres in pixels.
    let items: Vec<(Vec<u8>, [f32; 2])> = (0..12)
        .map(|i| {
            let (x0, y0) = (2 + (i * 7) % 24, 3 + (i * 11) % 23);
            let image = (0..size * size).flat_map(|p| {
                let inside = (x0..x0 + 6).contains(&(p % size)) && (y0..y0 + 6).contains(&(p / size));
                if inside { [230, 40, 40] } else { [60, 70, 80] }
            });
            (image.collect(), [x0 as f32 + 3.0, y0 as f32 + 3.0])
        })
        .collect();
    let images = Tensor::cat(items.iter().map(|(im, _)| genflow::diffusion::image_tensor(im, size, &dev)).collect(), 0);
    let truth: Vec<f32> = items.iter().flat_map(|(_, c)| [c[0] / size as f32 * 2.0 - 1.0, c[1] / size as f32 * 2.0 - 1.0]).collect();
    let truth = Tensor::<2>::from_data(burn::tensor::TensorData::new(truth, [items.len(), 2]), &dev);
    let error_px = |den: &Denoiser| -> f32 {
        let e = den.conditioning.predict_end(images.clone()).unwrap() - truth.clone();
        e.powi_scalar(2).sum_dim(1).sqrt().mean().into_scalar::<f32>() * size as f32 / 2.0
    };
    let first = error_px(&den);
    let mut opt = AdamWConfig::new().init();
    for _ in 0..150 {
        let loss = (den.conditioning.predict_end(images.clone()).unwrap() - truth.clone()).powi_scalar(2).mean();
        let grads = GradientsParams::from_grads(loss.backward(), &den);
        den = opt.step(3e-3, den, grads);
    }
    let last = error_px(&den);
    assert!(first > 5.0 && last < 2.0, "mean end error {first:.2} px -> {last:.2} px");
}

/// With the anchor, the generated flow ends where the head says; with the
/// image left out the head gives nothing and the flow is the model's own.
#[test]
fn an_anchored_flow_ends_at_the_heads_end_point() {
    let _serial = serial();
    let dev = device(ComputeDevice::Flex, 6).unwrap();
    let mut cfg = tiny();
    cfg.conditioning.end_point = true;
    cfg.end_anchor = true;
    let ae = cfg.init_autoencoder(&dev);
    let den = cfg.init_denoiser(16, &dev);
    let c = condition();
    let head: Vec<f32> = den.conditioning.predict_end(genflow::diffusion::image_tensor(&c.image, c.size, &dev)).unwrap().into_data().convert::<f32>().try_into_vec::<f32>().unwrap();
    let anchored = Sampling::of(&cfg);
    let flow = den.generate(&ae, &c, [5, 8, 8], &space(), &anchored, 9, &dev);
    // The flow's points less the keypoints (not less its own first frame, which the decoder need not put on them).
    let from_keypoints = |f: &genflow::flow::Flow| -> Vec<f32> {
        let mut v = normalise_flow(f, c.size);
        for k in 0..5 {
            for p in 0..64 {
                let (u, w, _) = f.at(k, p);
                v[(k * 3) * 64 + p] = (u - c.keypoints[p][0]) / (0.25 * c.size as f32);
                v[(k * 3 + 1) * 64 + p] = (w - c.keypoints[p][1]) / (0.25 * c.size as f32);
            }
        }
        v
    };
    let end = end_point(&from_keypoints(&flow), &c.keypoints, 5, 8, 8, c.size);
    let free = den.generate(&ae, &c, [5, 8, 8], &space(), &Sampling { end_anchor: false, ..anchored }, 9, &dev);
    assert_ne!(free, flow);
    assert!((end[0] - head[0]).abs() < 1e-4 && (end[1] - head[1]).abs() < 1e-4, "{end:?} against the head's {head:?}");
    for p in 0..8 * 8 {
        assert_eq!(free.at(0, p), flow.at(0, p), "the first frame stays");
    }
    let no_image = Sampling { drop: Some(ConditionPart::Image), ..anchored };
    assert_eq!(den.generate(&ae, &c, [5, 8, 8], &space(), &no_image, 9, &dev), den.generate(&ae, &c, [5, 8, 8], &space(), &Sampling { end_anchor: false, ..no_image }, 9, &dev));
}
