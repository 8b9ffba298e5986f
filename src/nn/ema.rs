//! An exponential moving average of a module's weights (Polyak averaging),
//! the copy diffusion models are usually sampled from: with small batches
//! the last weights carry the last few steps' gradient noise, their average
//! much less of it.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::Tensor;

/// `average` moved toward `current` (the same module, trained on):
/// every float weight becomes `decay * average + (1 - decay) * current`.
pub fn ema_update<M: Module>(average: M, current: &M, decay: f64) -> M {
    struct Weights(Vec<Tensor<1>>);
    impl ModuleVisitor for Weights {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let v = param.val();
            let n = v.shape().num_elements();
            self.0.push(v.reshape([n]));
        }
    }
    struct Blend {
        current: std::vec::IntoIter<Tensor<1>>,
        decay: f64,
    }
    impl ModuleMapper for Blend {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let now = self.current.next().expect("the average and the current module have the same weights");
            let decay = self.decay;
            param.map(|avg| {
                let dims = avg.dims();
                avg.mul_scalar(decay) + now.reshape(dims).mul_scalar(1.0 - decay)
            })
        }
    }
    let mut weights = Weights(Vec::new());
    current.visit(&mut weights);
    average.map(&mut Blend { current: weights.0.into_iter(), decay })
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};

    fn values(m: &Linear) -> Vec<f32> {
        m.weight.val().into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn the_average_moves_toward_the_current_weights_by_one_minus_decay() {
        let dev = crate::nn::device(crate::nn::ComputeDevice::Flex, 3).unwrap();
        let a = LinearConfig::new(3, 2).init(&dev);
        let b = LinearConfig::new(3, 2).init(&dev);
        let (va, vb) = (values(&a), values(&b));
        let avg = ema_update(a, &b, 0.9);
        for ((x, y), z) in va.iter().zip(&vb).zip(values(&avg)) {
            assert!((z - (0.9 * x + 0.1 * y)).abs() < 1e-6, "{z} from {x} and {y}");
        }
        // Decay 0: the current weights themselves.
        assert_eq!(values(&ema_update(avg, &b, 0.0)), vb);
    }
}
