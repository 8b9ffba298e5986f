//! Between burn's flex tensors and the f32 slices genflow's own CPU kernels
//! (`conv`, `activation`, `norm`) compute on.

use burn::backend::flex::FlexTensor;
use burn::backend::DispatchDevice;
use burn::tensor::{DType, Shape, Tensor, TensorData};

/// Whether genflow's kernels apply: an f32 tensor on the flex backend.
pub(crate) fn on_flex_f32<const D: usize>(x: &Tensor<D>) -> bool {
    matches!(x.device().without_autodiff().as_dispatch(), DispatchDevice::Flex(_)) && x.dtype() == DType::F32
}

/// The tensor with its values in order from the start of its storage.
pub(crate) fn contiguous(t: FlexTensor) -> FlexTensor {
    if t.is_contiguous() && t.layout().start_offset() == 0 { t } else { t.to_contiguous() }
}

/// The values of a tensor made `contiguous` (f32, checked by `on_flex_f32`).
pub(crate) fn values(t: &FlexTensor) -> &[f32] {
    t.as_slice::<f32>().expect("a contiguous f32 tensor")
}

pub(crate) fn tensor(values: Vec<f32>, shape: impl Into<Shape>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape.into()))
}

/// For the kernels' tests: `a` equals `b` (burn's) within `rel` of each value.
#[cfg(test)]
pub(crate) fn assert_close<const D: usize>(a: Tensor<D>, b: Tensor<D>, rel: f32, what: &str) {
    let (a, b) = (a.into_data().try_to_vec::<f32>().unwrap(), b.into_data().try_to_vec::<f32>().unwrap());
    assert_eq!(a.len(), b.len(), "{what}");
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert!((x - y).abs() < rel * (1.0 + y.abs()), "{what}[{i}]: {x} against burn's {y}");
    }
}
