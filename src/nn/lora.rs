//! A linear layer with an optional low-rank adapter (LoRA): y = W x + b +
//! s * B A x, with B zero-initialised so that the adapter starts as the
//! identity (the layer computes exactly what its base does).

use burn::module::Module;
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::tensor::{Device, Tensor};

#[derive(Module, Debug)]
pub struct LoraLinear {
    pub base: Linear,
    pub down: Option<Linear>,
    pub up: Option<Linear>,
    pub scale: f32,
}

#[derive(Clone, Debug)]
pub struct LoraLinearConfig {
    pub d_in: usize,
    pub d_out: usize,
    pub bias: bool,
    /// Rank of the adapter; 0 for none.
    pub rank: usize,
    /// alpha / rank scales the adapter's output.
    pub alpha: f32,
    /// Zero-initialise the base weight too (output projections of motion modules).
    pub zero_init: bool,
}

impl LoraLinearConfig {
    pub fn new(d_in: usize, d_out: usize) -> Self {
        Self { d_in, d_out, bias: true, rank: 0, alpha: 1.0, zero_init: false }
    }
    pub fn with_rank(mut self, rank: usize, alpha: f32) -> Self {
        self.rank = rank;
        self.alpha = alpha;
        self
    }
    pub fn with_bias(mut self, bias: bool) -> Self {
        self.bias = bias;
        self
    }
    pub fn zero_init(mut self) -> Self {
        self.zero_init = true;
        self
    }

    pub fn init(&self, device: &Device) -> LoraLinear {
        let mut base = LinearConfig::new(self.d_in, self.d_out).with_bias(self.bias);
        if self.zero_init {
            base = base.with_initializer(Initializer::Zeros);
        }
        let (down, up) = if self.rank > 0 {
            (
                Some(LinearConfig::new(self.d_in, self.rank).with_bias(false).init(device)),
                Some(LinearConfig::new(self.rank, self.d_out).with_bias(false).with_initializer(Initializer::Zeros).init(device)),
            )
        } else {
            (None, None)
        };
        LoraLinear { base: base.init(device), down, up, scale: self.alpha / self.rank.max(1) as f32 }
    }
}

impl LoraLinear {
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let y = self.base.forward(x.clone());
        match (&self.down, &self.up) {
            (Some(down), Some(up)) => y + up.forward(down.forward(x)).mul_scalar(self.scale),
            _ => y,
        }
    }

    pub fn has_adapter(&self) -> bool {
        self.down.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn lora_starts_as_the_base_layer() {
        let (_seeded, device) = crate::nn::seeded_for_test(4);
        let with = LoraLinearConfig::new(8, 6).with_rank(4, 4.0).init(&device);
        assert!(with.has_adapter());
        let x = Tensor::<2>::random([3, 8], Distribution::Normal(0.0, 1.0), &device);
        let base = with.base.forward(x.clone());
        let diff: f32 = (with.forward(x) - base).abs().max().into_scalar();
        assert_eq!(diff, 0.0);
    }
}
