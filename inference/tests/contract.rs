//! Every contract violation is caught at load with one message naming model, tensor, expected and
//! found; strict provider mode refuses CUDA/TensorRT on the CPU-only wheel.

mod common;

use inference::contract::{ContractParams, ModelKind};
use inference::session::{load_model, Provider, SessionConfig};
use inference::InferenceError;

fn load_err(kind: ModelKind, file: &str) -> String {
    let e = load_model(
        &common::rt(),
        kind,
        &common::model(file),
        &SessionConfig::cpu(1),
        &ContractParams::test_small(),
    )
    .expect_err(file);
    assert!(matches!(e, InferenceError::Contract(_)), "{file}: {e}");
    e.to_string()
}

#[test]
fn good_models_pass_the_contract() {
    let rt = common::rt();
    for kind in ModelKind::ALL {
        let m = load_model(
            &rt,
            kind,
            &common::model(kind.name()),
            &SessionConfig::cpu(1),
            &ContractParams::test_small(),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.providers, vec![Provider::Cpu]);
    }
    // the NaN denoiser satisfies the contract too: it fails at run time, not at load
    load_model(
        &rt,
        ModelKind::Dit,
        &common::model("dit_nan"),
        &SessionConfig::cpu(1),
        &ContractParams::test_small(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn wrong_name_is_named() {
    let m = load_err(ModelKind::TextEncoder, "bad_name_text_encoder");
    assert_eq!(
        m,
        "model text_encoder: tensor text_emb: expected output text_emb f32 [1, L, 8], found no such output; the model's outputs are [embedding]"
    );
}

#[test]
fn wrong_dtype_is_named() {
    let m = load_err(ModelKind::TextEncoder, "bad_dtype_text_encoder");
    assert!(
        m.starts_with(
            "model text_encoder: tensor token_ids: expected i64 [1, L], found i32 [1, L]"
        ),
        "{m}"
    );
}

#[test]
fn wrong_rank_is_named() {
    let m = load_err(ModelKind::Dit, "bad_rank_dit");
    assert!(
        m.starts_with(
            "model dit: tensor latent: expected f32 [1, 4, 3, 4, 4], found f32 [1, 4, 3, 16]"
        ),
        "{m}"
    );
}

#[test]
fn wrong_dim_is_named() {
    let m = load_err(ModelKind::Dit, "bad_dim_dit");
    assert!(
        m.starts_with(
            "model dit: tensor latent: expected f32 [1, 4, 3, 4, 4], found f32 [1, 5, 3, 4, 4]"
        ),
        "{m}"
    );
}

#[test]
fn a_model_of_the_wrong_kind_is_caught() {
    // the decoder where the extractor belongs: first missing input named
    let m = load_err(ModelKind::ActionExtractor, "vae_decoder");
    assert!(
        m.starts_with("model action_extractor: tensor clip: expected input clip"),
        "{m}"
    );
}

#[test]
fn missing_file_is_named() {
    let e = load_model(
        &common::rt(),
        ModelKind::Dit,
        &common::model("no_such_model"),
        &SessionConfig::cpu(1),
        &ContractParams::test_small(),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("model dit") && e.contains("no_such_model.onnx") && e.contains("no such file"),
        "{e}"
    );
}

#[test]
fn strict_mode_refuses_unavailable_cuda() {
    let _rt = common::rt();
    let strict = SessionConfig::from_names(&["cuda", "cpu"], true, 1, None, false).unwrap();
    let e = strict.resolve().unwrap_err().to_string();
    assert!(
        e.starts_with("execution provider cuda requested (inference.strict_providers = true) but not available")
            && e.contains("available: [cpu]"),
        "{e}"
    );
    let e = load_model(
        &_rt,
        ModelKind::Dit,
        &common::model("dit"),
        &strict,
        &ContractParams::test_small(),
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            InferenceError::ProviderUnavailable {
                provider: "cuda",
                ..
            }
        ),
        "{e}"
    );
    // not strict: the preference list falls through to the CPU
    let lax = SessionConfig::from_names(
        &["tensorrt", "cuda", "cpu"],
        false,
        2,
        Some("/tmp/trt".into()),
        true,
    )
    .unwrap();
    assert_eq!(lax.resolve().unwrap(), vec![Provider::Cpu]);
    let m = load_model(
        &_rt,
        ModelKind::Dit,
        &common::model("dit"),
        &lax,
        &ContractParams::test_small(),
    )
    .unwrap();
    assert_eq!(m.providers, vec![Provider::Cpu]);
    // config errors name the key
    let e = SessionConfig::from_names(&["cuda", "gpu"], false, 1, None, false)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("inference.providers") && e.contains("\"gpu\""),
        "{e}"
    );
    let e = SessionConfig::from_names(&["cpu"], false, 0, None, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("inference.intra_threads"), "{e}");
}
