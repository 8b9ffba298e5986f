//! Sinusoidal embeddings: of diffusion timesteps and frame positions
//! (1-D), and of keypoint coordinates (2-D sin-cos).

use burn::tensor::{Device, Tensor, TensorData};

/// The sinusoidal embedding of scalar positions: for each, `dim` numbers,
/// sin then cos of pos / 10000^(2i/dim).
pub fn sinusoidal(positions: &[f32], dim: usize) -> Vec<f32> {
    let half = dim / 2;
    let mut out = Vec::with_capacity(positions.len() * dim);
    for &p in positions {
        for i in 0..half {
            out.push((p / 10000f32.powf(i as f32 / half as f32)).sin());
        }
        for i in 0..half {
            out.push((p / 10000f32.powf(i as f32 / half as f32)).cos());
        }
        out.extend(std::iter::repeat_n(0.0, dim - 2 * half));
    }
    out
}

/// `sinusoidal` as a [N, dim] tensor.
pub fn sinusoidal_tensor(positions: &[f32], dim: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(sinusoidal(positions, dim), [positions.len(), dim]), device)
}

/// The 2-D sin-cos embedding of points (u, v): half the width encodes u,
/// half encodes v, each as `sinusoidal` of the coordinate times `scale`.
pub fn sincos_2d(points: &[[f32; 2]], dim: usize, scale: f32) -> Vec<f32> {
    let half = dim / 2;
    let us: Vec<f32> = points.iter().map(|p| p[0] * scale).collect();
    let vs: Vec<f32> = points.iter().map(|p| p[1] * scale).collect();
    let (eu, ev) = (sinusoidal(&us, half), sinusoidal(&vs, dim - half));
    let mut out = Vec::with_capacity(points.len() * dim);
    for i in 0..points.len() {
        out.extend_from_slice(&eu[i * half..(i + 1) * half]);
        out.extend_from_slice(&ev[i * (dim - half)..(i + 1) * (dim - half)]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sinusoidal_starts_at_sin_zero_cos_one() {
        let e = sinusoidal(&[0.0, 1.0], 8);
        assert_eq!(e.len(), 16);
        assert_eq!(&e[0..4], &[0.0; 4]);
        assert_eq!(&e[4..8], &[1.0; 4]);
        assert!((e[8] - 1f32.sin()).abs() < 1e-6);
    }

    #[test]
    fn sincos_2d_separates_coordinates() {
        let e = sincos_2d(&[[1.0, 0.0], [0.0, 1.0]], 8, 1.0);
        assert_eq!(e.len(), 16);
        assert_ne!(&e[0..4], &e[8..12], "u differs");
        assert_eq!(&e[4..8], &sinusoidal(&[0.0], 4)[..]);
    }
}
