//! Helpers shared by the pipeline stages: preallocated tensors and checked output copies.

use ort::session::SessionOutputs;
use ort::value::Tensor;

use crate::error::{ort_err, InferenceError, Result};

/// A zero-filled f32 tensor of `shape`, allocated once.
pub(crate) fn zeros_f32(model: &'static str, shape: &[usize]) -> Result<Tensor<f32>> {
    let n: usize = shape.iter().product();
    Tensor::from_array((shape.to_vec(), vec![0.0f32; n])).map_err(ort_err(model))
}

/// A zero-filled i64 tensor of `shape`, allocated once.
pub(crate) fn zeros_i64(model: &'static str, shape: &[usize]) -> Result<Tensor<i64>> {
    let n: usize = shape.iter().product();
    Tensor::from_array((shape.to_vec(), vec![0i64; n])).map_err(ort_err(model))
}

/// Mutable data of a tensor made by [`zeros_f32`].
pub(crate) fn data_mut<T: ort::value::PrimitiveTensorElementType + std::fmt::Debug>(
    t: &mut Tensor<T>,
) -> &mut [T] {
    t.extract_tensor_mut().1
}

/// The f32 data of output `name`, checked: present, `expect_len` elements (finiteness left to
/// the caller, who checks it while copying).
pub(crate) fn output_len_checked<'a>(
    outs: &'a SessionOutputs<'_>,
    model: &'static str,
    name: &'static str,
    expect_len: usize,
) -> Result<&'a [f32]> {
    let v = outs.get(name).ok_or_else(|| InferenceError::Ort {
        model,
        message: format!("no output {name}"),
    })?;
    let (shape, data) = v.try_extract_tensor::<f32>().map_err(ort_err(model))?;
    if data.len() != expect_len {
        return Err(InferenceError::Ort {
            model,
            message: format!(
                "output {name} has shape {shape} ({} elements), expected {expect_len}",
                data.len()
            ),
        });
    }
    Ok(data)
}

/// The f32 data of output `name`, checked: present, `expect_len` elements, all finite.
pub(crate) fn output<'a>(
    outs: &'a SessionOutputs<'_>,
    model: &'static str,
    name: &'static str,
    expect_len: usize,
) -> Result<&'a [f32]> {
    let data = output_len_checked(outs, model, name, expect_len)?;
    if let Some(index) = data.iter().position(|v| !v.is_finite()) {
        return Err(InferenceError::NonFinite {
            model,
            tensor: name,
            index,
        });
    }
    Ok(data)
}
