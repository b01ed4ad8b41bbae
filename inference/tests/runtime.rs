//! The ONNX Runtime that `scripts/setup` installed loads through `ort`, and a tiny model's output
//! matches values computed here independently (plain f64 arithmetic).

use inference::runtime::{init_runtime, locate_onnxruntime};
use ort::session::Session;
use ort::value::Tensor;
use std::path::Path;

fn model(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models/test")
        .join(name)
}

#[test]
fn tiny_model_matches_independent_values() {
    let rt = init_runtime(None).unwrap_or_else(|e| panic!("{e}"));
    assert!(rt.library.to_string_lossy().contains("libonnxruntime.so"));
    let mut session = Session::builder(&rt.env)
        .expect("session builder")
        .with_intra_threads(1)
        .expect("intra threads")
        .commit_from_file(model("affine_tanh.onnx"))
        .expect("load models/test/affine_tanh.onnx");
    let x: Vec<f32> = vec![1.0, -2.0, 0.5, 3.0, 0.0, 0.25, -1.5, 2.0];
    let input = Tensor::from_array(([2usize, 4], x.clone())).expect("tensor");
    let outputs = session.run(ort::inputs!["x" => input]).expect("run");
    let (shape, y) = outputs["y"]
        .try_extract_tensor::<f32>()
        .expect("f32 output");
    assert_eq!(&**shape, &[2i64, 3]);
    // independent: W[i][j] = (3i + j - 5.5) / 10, b = [0.1, -0.2, 0.3]
    let b = [0.1f64, -0.2, 0.3];
    for n in 0..2 {
        for j in 0..3 {
            let mut z = b[j];
            for i in 0..4 {
                z += f64::from(x[n * 4 + i]) * ((3 * i + j) as f64 - 5.5) / 10.0;
            }
            let want = z.tanh();
            let got = f64::from(y[n * 3 + j]);
            assert!(
                (got - want).abs() < 1e-6,
                "y[{n}][{j}] = {got}, want {want}"
            );
        }
    }
}

#[test]
fn explicit_missing_path_is_named() {
    let e =
        locate_onnxruntime(Some(Path::new("/nonexistent/libonnxruntime.so"))).expect_err("missing");
    let msg = e.to_string();
    assert!(
        msg.contains("/nonexistent/libonnxruntime.so") && msg.contains("inference.ort_dylib_path"),
        "{msg}"
    );
}
