//! Learning-rate schedules shared by the training loops.

/// Linear warm-up over the first 50 steps (or a tenth of the run, if
/// shorter), then a cosine from `lr` down to a tenth of it at `steps`.
pub fn warmup_cosine(lr: f64, step: usize, steps: usize) -> f64 {
    let warm = 50.min(steps / 10).max(1);
    if step < warm {
        return lr * (step + 1) as f64 / warm as f64;
    }
    let progress = (step - warm) as f64 / (steps - warm).max(1) as f64;
    lr * (0.1 + 0.9 * 0.5 * (1.0 + (std::f64::consts::PI * progress.min(1.0)).cos()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warms_up_peaks_and_ends_at_a_tenth() {
        assert!((warmup_cosine(1.0, 0, 1000) - 0.02).abs() < 1e-12);
        assert!((warmup_cosine(1.0, 49, 1000) - 1.0).abs() < 1e-12);
        assert!((warmup_cosine(1.0, 50, 1000) - 1.0).abs() < 1e-12);
        assert!((warmup_cosine(1.0, 1000, 1000) - 0.1).abs() < 1e-12);
        assert!(warmup_cosine(1.0, 500, 1000) < warmup_cosine(1.0, 400, 1000));
    }
}
