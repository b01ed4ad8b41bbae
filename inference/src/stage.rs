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
    if !all_finite(data) {
        return Err(InferenceError::NonFinite {
            model,
            tensor: name,
            index: data.iter().position(|v| !v.is_finite()).unwrap_or(0),
        });
    }
    Ok(data)
}

/// Whether every value is finite: a branch-free AND per block of 1024 (vectorized; an
/// early-exit `position` is not), stopping at the first bad block.
pub(crate) fn all_finite(data: &[f32]) -> bool {
    data.chunks(1024)
        .all(|c| c.iter().fold(true, |ok, v| ok & v.is_finite()))
}

#[cfg(test)]
mod tests {
    use super::all_finite;

    #[test]
    fn all_finite_finds_every_kind_of_non_finite_anywhere() {
        let mut v = vec![1.5f32; 1000];
        v[17] = -f32::MAX;
        v[18] = f32::MIN_POSITIVE / 2.0; // subnormal: finite
        assert!(all_finite(&v));
        assert!(all_finite(&[]));
        for bad in [f32::NAN, -f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            for at in [0, 255, 256, 999] {
                let mut w = v.clone();
                w[at] = bad;
                assert!(!all_finite(&w), "{bad} at {at}");
            }
        }
    }
}
