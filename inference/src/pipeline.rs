//! The imagination pipeline: (frame, instruction, capture pose) -> world-frame polyline.
//!
//! ## Stages
//! 1. `text_encoder`: tokens -> text embedding (tokenizer: [`crate::tokenizer`]);
//! 2. `vae_encoder`: the frame o_t (downsampled to the contract's frame size) -> condition latent;
//! 3. `dit` x m: Euler flow-matching steps from seeded noise ([`crate::sampler`]);
//! 4. `vae_decoder`: latent -> F frames in [-1, 1], frame-major, written by ONNX Runtime straight
//!    into the pipeline's clip tensor (I/O binding);
//! 5. `action_extractor` over sliding windows, merged, smoothed, composed and anchored
//!    ([`crate::extract`]), then validated ([`crate::polyline::validate`]).
//!
//! ## Allocation
//! Every input tensor and every buffer is allocated once in [`Pipeline::load`] and reused across
//! steps and runs; the small model outputs are copied out of ONNX Runtime's arena into them, the
//! decoded clip (13 MB for the bench models, 64 MB for ImagineUAV's) is not copied at all: the
//! decoder writes it into a bound tensor and the extractor's windows are views of it.
//!
//! ## Non-finite values
//! Every model output the pipeline's own code consumes is checked (text embedding, condition
//! latent, every denoiser velocity, the extractor's motions and confidences) and a NaN or
//! infinity stops the run with [`InferenceError::NonFinite`] naming model and tensor; the
//! polyline is validated before it is published. The decoded clip goes from one model to the
//! next without passing through this code (on a GPU it would not even reach host memory), so it
//! is not scanned on the way: when the extractor's output is not finite, the clip is scanned
//! then, and a non-finite clip is reported as the decoder's (`vae_decoder` / `frames`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use ort::memory::Allocator;
use ort::session::IoBinding;
use ort::value::{Tensor, TensorRef};

use crate::contract::{ContractParams, ModelKind};
use crate::error::{ort_err, InferenceError, Result};
use crate::extract::{self, ExtractConfig, MotionMerger};
use crate::frames::Frame256;
use crate::polyline::{self, Polyline, PolylineLimits, Pose};
use crate::runtime::Runtime;
use crate::sampler::{self, NoiseRng, SamplerConfig};
use crate::session::{load_model, ModelSession, SessionConfig};
use crate::stage::{all_finite, data_mut, output, output_len_checked, zeros_f32, zeros_i64};
use crate::tokenizer::{HashTokenizer, Tokenizer};

/// Where the five models are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelPaths {
    /// `text_encoder.onnx`
    pub text_encoder: PathBuf,
    /// `vae_encoder.onnx`
    pub vae_encoder: PathBuf,
    /// `dit.onnx`
    pub dit: PathBuf,
    /// `vae_decoder.onnx`
    pub vae_decoder: PathBuf,
    /// `action_extractor.onnx`
    pub action_extractor: PathBuf,
}

impl ModelPaths {
    /// `<dir>/<model name>.onnx` for each model (`inference.model_dir`).
    pub fn in_dir(dir: &Path) -> ModelPaths {
        let p = |k: ModelKind| dir.join(format!("{}.onnx", k.name()));
        ModelPaths {
            text_encoder: p(ModelKind::TextEncoder),
            vae_encoder: p(ModelKind::VaeEncoder),
            dit: p(ModelKind::Dit),
            vae_decoder: p(ModelKind::VaeDecoder),
            action_extractor: p(ModelKind::ActionExtractor),
        }
    }
}

/// Everything the pipeline is configured with.
#[derive(Debug, Clone, PartialEq)]
pub struct PipelineConfig {
    /// Providers and threads.
    pub session: SessionConfig,
    /// Contract sizes.
    pub params: ContractParams,
    /// Denoising.
    pub sampler: SamplerConfig,
    /// Windows and smoothing.
    pub extract: ExtractConfig,
    /// Polyline bounds.
    pub limits: PolylineLimits,
    /// Token row length L fed to the text encoder.
    pub max_tokens: usize,
    /// Vocabulary of the default [`HashTokenizer`].
    pub vocab_size: i64,
    /// Run every stage once at load (first-run costs — arena growth, TensorRT engine build —
    /// paid at start-up rather than on the first request).
    pub warmup: bool,
}

impl PipelineConfig {
    /// For the generated test models on CPU, one thread.
    pub fn test_small() -> PipelineConfig {
        PipelineConfig {
            session: SessionConfig::cpu(1),
            params: ContractParams::test_small(),
            sampler: SamplerConfig::default(),
            extract: ExtractConfig::default(),
            limits: PolylineLimits::default(),
            max_tokens: 16,
            vocab_size: 64,
            warmup: true,
        }
    }
}

impl PipelineConfig {
    /// For the bench models (`models/test/bench/`) on CPU, one thread, windows of 8 by 4.
    pub fn bench() -> PipelineConfig {
        PipelineConfig {
            params: ContractParams::bench(),
            extract: ExtractConfig {
                stride: 4,
                min_confidence: 0.0,
            },
            ..PipelineConfig::test_small()
        }
    }
}

/// Time spent in each stage of the last run, µs.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Tokenizer + text encoder.
    pub text_us: f64,
    /// Frame conversion + VAE encoder.
    pub encode_us: f64,
    /// Noise + all denoiser steps.
    pub denoise_us: f64,
    /// VAE decoder.
    pub decode_us: f64,
    /// Action extractor windows.
    pub extract_us: f64,
    /// Merge, smoothing, composition, validation.
    pub compose_us: f64,
}

impl StageTimes {
    /// Sum of the stages, µs.
    pub fn total_us(&self) -> f64 {
        self.text_us
            + self.encode_us
            + self.denoise_us
            + self.decode_us
            + self.extract_us
            + self.compose_us
    }
}

fn us(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e6
}

/// The action extractor stage on its own (the analytic tests drive it with synthetic clips).
pub struct ActionExtractor {
    model: ModelSession,
    params: ContractParams,
    cfg: ExtractConfig,
    merger: MotionMerger,
    poses: Vec<Pose>,
    max_frames: usize,
}

impl std::fmt::Debug for ActionExtractor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ActionExtractor")
            .field("params", &self.params)
            .finish()
    }
}

impl ActionExtractor {
    /// Loads and checks the model; buffers for clips of up to `max_frames` frames.
    ///
    /// # Errors
    /// As [`load_model`], or [`InferenceError::Config`] for a stride outside 1..window.
    pub fn load(
        rt: &Runtime,
        path: &Path,
        session: &SessionConfig,
        params: ContractParams,
        cfg: ExtractConfig,
        max_frames: usize,
    ) -> Result<ActionExtractor> {
        let w = params.window as usize;
        if cfg.stride == 0 || cfg.stride >= w {
            return Err(InferenceError::Config {
                key: "extract.stride",
                message: format!(
                    "{}; allowed 1..={} (window {w}, windows must overlap)",
                    cfg.stride,
                    w - 1
                ),
            });
        }
        let model = load_model(rt, ModelKind::ActionExtractor, path, session, &params)?;
        Ok(ActionExtractor {
            model,
            params,
            cfg,
            merger: MotionMerger::new(max_frames.saturating_sub(1)),
            poses: Vec::with_capacity(max_frames),
            max_frames,
        })
    }

    fn frame_count(&self, frames: &[f32]) -> Result<usize> {
        let s = self.params.frame_size as usize;
        let w = self.params.window as usize;
        let per = 3 * s * s;
        let f = frames.len() / per;
        if f * per != frames.len() || f < w || f > self.max_frames {
            return Err(InferenceError::Extraction(format!(
                "clip of {} values is not F x 3 x {s} x {s} with {w} <= F <= {}",
                frames.len(),
                self.max_frames
            )));
        }
        Ok(f)
    }

    /// Runs the windows over `frames` (frame-major [F, 3, S, S], values in [-1, 1]; each window
    /// is a zero-copy view of it), merges, smooths and composes from `anchor` into `out`.
    /// Returns how many motions were smoothed.
    ///
    /// # Errors
    /// [`InferenceError::Extraction`] for a clip shorter than a window, longer than the buffers,
    /// or with no confident motion; [`InferenceError::NonFinite`] for NaN/Inf outputs.
    pub fn extract(
        &mut self,
        frames: &[f32],
        anchor: &Pose,
        stamp_ns: u64,
        out: &mut Polyline,
    ) -> Result<usize> {
        let f = self.frame_count(frames)?;
        let s = self.params.frame_size as usize;
        let w = self.params.window as usize;
        let per = 3 * s * s;
        self.merger.reset(f - 1);
        for start in extract::window_starts(f, w, self.cfg.stride) {
            let view = &frames[start * per..(start + w) * per];
            let clip = TensorRef::from_array_view(([1usize, w, 3, s, s], view))
                .map_err(ort_err("action_extractor"))?;
            let outs = self
                .model
                .session
                .run(ort::inputs!["clip" => clip])
                .map_err(ort_err("action_extractor"))?;
            let rel = output(&outs, "action_extractor", "rel_pose", (w - 1) * 6)?;
            let conf = output(&outs, "action_extractor", "confidence", w - 1)?;
            self.merger.add(start, rel, conf);
        }
        self.merger
            .finish()
            .map_err(|i| InferenceError::Extraction(format!("motion {i} covered by no window")))?;
        let m = &mut self.merger;
        let replaced =
            extract::smooth_low_confidence(&mut m.motions, &m.confidence, self.cfg.min_confidence)
                .ok_or_else(|| {
                    InferenceError::Extraction(format!(
                        "no motion has confidence >= {}",
                        self.cfg.min_confidence
                    ))
                })?;
        out.stamp_ns = stamp_ns;
        extract::compose(anchor, &m.motions, &m.confidence, out, &mut self.poses)?;
        Ok(replaced)
    }

    /// World poses of the points of the last [`ActionExtractor::extract`] (point 0 = anchor).
    pub fn poses(&self) -> &[Pose] {
        &self.poses
    }

    /// Merged motions and confidences of the last clip (after smoothing).
    pub fn motions(&self) -> (&[extract::Motion], &[f32]) {
        (&self.merger.motions, &self.merger.confidence)
    }

    /// The same `session.run` calls as [`ActionExtractor::extract`] on `frames`, outputs dropped.
    pub(crate) fn bare_runs(&mut self, frames: &[f32]) -> Result<()> {
        let f = self.frame_count(frames)?;
        let s = self.params.frame_size as usize;
        let w = self.params.window as usize;
        let per = 3 * s * s;
        for start in extract::window_starts(f, w, self.cfg.stride) {
            let view = &frames[start * per..(start + w) * per];
            let clip = TensorRef::from_array_view(([1usize, w, 3, s, s], view))
                .map_err(ort_err("action_extractor"))?;
            drop(
                self.model
                    .session
                    .run(ort::inputs!["clip" => clip])
                    .map_err(ort_err("action_extractor"))?,
            );
        }
        Ok(())
    }
}

/// The whole pipeline, loaded and warmed up.
pub struct Pipeline {
    text: ModelSession,
    venc: ModelSession,
    dit: ModelSession,
    vdec: ModelSession,
    extractor: ActionExtractor,
    tokenizer: Box<dyn Tokenizer>,
    cfg: PipelineConfig,
    ts: Vec<f64>,
    tokens: Tensor<i64>,
    frame_in: Tensor<f32>,
    cond: Tensor<f32>,
    text_emb: Tensor<f32>,
    latent: Tensor<f32>,
    timestep: Tensor<f32>,
    /// The decoded clip, frame-major [1, F, 3, S, S], allocated by ONNX Runtime and bound as the
    /// decoder's output.
    frames: Tensor<f32>,
    /// The decoder's binding: input `latent`, output `frames`.
    vdec_binding: IoBinding,
    last: StageTimes,
    last_bare: StageTimes,
}

impl std::fmt::Debug for Pipeline {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pipeline").field("cfg", &self.cfg).finish()
    }
}

impl Pipeline {
    /// Loads the five models (each checked against the contract), allocates every buffer and,
    /// with `cfg.warmup`, runs the pipeline once.
    ///
    /// # Errors
    /// The first model that fails to load or breaks the contract, a bad sampler/extractor
    /// setting, or a failed warm-up run.
    pub fn load(rt: &Runtime, paths: &ModelPaths, cfg: PipelineConfig) -> Result<Pipeline> {
        let p = cfg.params;
        let ts = sampler::timesteps(&cfg.sampler)?;
        if cfg.max_tokens == 0 || cfg.vocab_size < 2 {
            return Err(InferenceError::Config {
                key: "tokenizer",
                message: format!(
                    "max_tokens {} (>= 1), vocab_size {} (>= 2)",
                    cfg.max_tokens, cfg.vocab_size
                ),
            });
        }
        let sc = &cfg.session;
        let text = load_model(rt, ModelKind::TextEncoder, &paths.text_encoder, sc, &p)?;
        let venc = load_model(rt, ModelKind::VaeEncoder, &paths.vae_encoder, sc, &p)?;
        let dit = load_model(rt, ModelKind::Dit, &paths.dit, sc, &p)?;
        let vdec = load_model(rt, ModelKind::VaeDecoder, &paths.vae_decoder, sc, &p)?;
        let f = p.frames as usize;
        let extractor = ActionExtractor::load(rt, &paths.action_extractor, sc, p, cfg.extract, f)?;
        let (c, t, h, w) = (
            p.latent_channels as usize,
            p.latent_frames as usize,
            p.latent_h as usize,
            p.latent_w as usize,
        );
        let s = p.frame_size as usize;
        let l = cfg.max_tokens;
        let latent = zeros_f32("dit", &[1, c, t, h, w])?;
        let mut frames = Tensor::<f32>::new(&Allocator::default(), [1, f, 3, s, s])
            .map_err(ort_err("vae_decoder"))?;
        data_mut(&mut frames).fill(0.0);
        let mut vdec_binding = vdec
            .session
            .create_binding()
            .map_err(ort_err("vae_decoder"))?;
        vdec_binding
            .bind_input("latent", &latent)
            .and_then(|()| vdec_binding.bind_output("frames", &mut frames))
            .map_err(ort_err("vae_decoder"))?;
        let mut pipe = Pipeline {
            tokens: zeros_i64("text_encoder", &[1, l])?,
            frame_in: zeros_f32("vae_encoder", &[1, 3, s, s])?,
            cond: zeros_f32("vae_encoder", &[1, c, 1, h, w])?,
            text_emb: zeros_f32("text_encoder", &[1, l, p.text_dim as usize])?,
            latent,
            timestep: zeros_f32("dit", &[1])?,
            frames,
            vdec_binding,
            tokenizer: Box::new(HashTokenizer {
                vocab_size: cfg.vocab_size,
            }),
            text,
            venc,
            dit,
            vdec,
            extractor,
            ts,
            cfg,
            last: StageTimes::default(),
            last_bare: StageTimes::default(),
        };
        if pipe.cfg.warmup {
            let frame = Frame256::black();
            pipe.imagine_latent(&frame, "warm up", 0)?;
            pipe.decode()?;
        }
        Ok(pipe)
    }

    /// Replaces the tokenizer (the real text encoder's own).
    pub fn set_tokenizer(&mut self, tokenizer: Box<dyn Tokenizer>) {
        self.tokenizer = tokenizer;
    }

    /// The configuration.
    pub fn config(&self) -> &PipelineConfig {
        &self.cfg
    }

    /// Providers the sessions were registered with (the denoiser's; all stages share the config).
    pub fn providers(&self) -> &[crate::session::Provider] {
        &self.dit.providers
    }

    /// Stage times of the last run.
    pub fn last_times(&self) -> StageTimes {
        self.last
    }

    /// Stage times of the last [`Pipeline::bare_runs`] (the same stages' `session.run` calls
    /// only; `compose_us` 0): what each stage of [`Pipeline::last_times`] is compared against.
    pub fn last_bare_times(&self) -> StageTimes {
        self.last_bare
    }

    /// The latent after the last [`Pipeline::imagine_latent`], [1, C, T, H, W] flattened.
    pub fn latent(&self) -> &[f32] {
        self.latent.extract_tensor().1
    }

    /// The condition latent of the last frame, [1, C, 1, H, W] flattened.
    pub fn cond_latent(&self) -> &[f32] {
        self.cond.extract_tensor().1
    }

    /// The text embedding of the last instruction, [1, L, D] flattened.
    pub fn text_embedding(&self) -> &[f32] {
        self.text_emb.extract_tensor().1
    }

    /// The frames of the last [`Pipeline::decode`], frame-major [F, 3, S, S].
    pub fn frames(&self) -> &[f32] {
        self.frames.extract_tensor().1
    }

    /// Stages 1-3: text, condition, seeded denoising into the latent buffer.
    ///
    /// # Errors
    /// ONNX Runtime errors or non-finite outputs, naming the model.
    pub fn imagine_latent(&mut self, frame: &Frame256, instruction: &str, seed: u64) -> Result<()> {
        let p = self.cfg.params;
        let t0 = Instant::now();
        self.tokenizer
            .encode(instruction, data_mut(&mut self.tokens));
        {
            let outs = self
                .text
                .session
                .run(ort::inputs!["token_ids" => &self.tokens])
                .map_err(ort_err("text_encoder"))?;
            let n = self.cfg.max_tokens * p.text_dim as usize;
            let e = output(&outs, "text_encoder", "text_emb", n)?;
            data_mut(&mut self.text_emb).copy_from_slice(e);
        }
        self.last.text_us = us(t0);

        let t0 = Instant::now();
        frame
            .to_planar(p.frame_size as usize, data_mut(&mut self.frame_in))
            .map_err(InferenceError::Extraction)?;
        {
            let outs = self
                .venc
                .session
                .run(ort::inputs!["frame" => &self.frame_in])
                .map_err(ort_err("vae_encoder"))?;
            let e = output(&outs, "vae_encoder", "cond_latent", p.cond_len())?;
            data_mut(&mut self.cond).copy_from_slice(e);
        }
        self.last.encode_us = us(t0);

        let t0 = Instant::now();
        NoiseRng::new(seed).fill_normal(data_mut(&mut self.latent));
        let scale = self.cfg.sampler.timestep_scale;
        for k in 0..self.ts.len() - 1 {
            data_mut(&mut self.timestep)[0] = (self.ts[k] * scale) as f32;
            let outs = self
                .dit
                .session
                .run(ort::inputs![
                    "latent" => &self.latent,
                    "timestep" => &self.timestep,
                    "text_emb" => &self.text_emb,
                    "cond_latent" => &self.cond
                ])
                .map_err(ort_err("dit"))?;
            let v = output_len_checked(&outs, "dit", "velocity", p.latent_len())?;
            let dt = self.ts[k + 1] - self.ts[k];
            if !sampler::euler_step_checked(data_mut(&mut self.latent), v, dt) {
                return Err(InferenceError::NonFinite {
                    model: "dit",
                    tensor: "velocity",
                    index: v.iter().position(|x| !x.is_finite()).unwrap_or(0),
                });
            }
        }
        self.last.denoise_us = us(t0);
        Ok(())
    }

    /// Stage 4: the latent buffer -> frames. The decoder emits them frame-major [1, F, 3, S, S]
    /// (the contract; a channel-major VAE is exported with a final Transpose, which TensorRT
    /// fuses), so every extractor window is a contiguous view, and writes them into the bound
    /// clip tensor: nothing is copied or scanned here (see the module docs on non-finite values).
    ///
    /// # Errors
    /// ONNX Runtime errors.
    pub fn decode(&mut self) -> Result<()> {
        let t0 = Instant::now();
        self.run_decoder()?;
        self.last.decode_us = us(t0);
        Ok(())
    }

    /// One decoder run through its binding (the pipeline's and the bare baseline's call).
    fn run_decoder(&mut self) -> Result<()> {
        drop(
            self.vdec
                .session
                .run_binding(&self.vdec_binding)
                .map_err(ort_err("vae_decoder"))?,
        );
        Ok(())
    }

    /// A non-finite extractor output is the decoder's fault if the clip it read is not finite.
    fn blame_clip(&self, e: InferenceError) -> InferenceError {
        if !matches!(e, InferenceError::NonFinite { .. }) {
            return e;
        }
        let clip = self.frames();
        if all_finite(clip) {
            return e;
        }
        InferenceError::NonFinite {
            model: "vae_decoder",
            tensor: "frames",
            index: clip.iter().position(|v| !v.is_finite()).unwrap_or(0),
        }
    }

    /// The whole pipeline: imagines the clip for (`frame`, `instruction`), extracts the motion
    /// and writes the validated polyline anchored at `capture` into `out`.
    ///
    /// # Errors
    /// Any stage's error; [`InferenceError::Invalid`] when the polyline fails validation
    /// (`out` then holds the rejected polyline, which must not be published).
    pub fn imagine(
        &mut self,
        frame: &Frame256,
        instruction: &str,
        capture: &Pose,
        stamp_ns: u64,
        seed: u64,
        out: &mut Polyline,
    ) -> Result<()> {
        self.imagine_latent(frame, instruction, seed)?;
        self.decode()?;
        let t0 = Instant::now();
        let clip = self.frames.extract_tensor().1;
        if let Err(e) = self.extractor.extract(clip, capture, stamp_ns, out) {
            return Err(self.blame_clip(e));
        }
        self.last.extract_us = us(t0);
        let t0 = Instant::now();
        polyline::validate(out, &self.cfg.limits)?;
        self.last.compose_us = us(t0);
        Ok(())
    }

    /// The extractor stage.
    pub fn extractor(&self) -> &ActionExtractor {
        &self.extractor
    }

    /// The bench baseline: every `session.run` of one [`Pipeline::imagine`] (same models, same
    /// preallocated inputs, same count of calls), outputs dropped, nothing else.
    ///
    /// # Errors
    /// ONNX Runtime errors.
    pub fn bare_runs(&mut self) -> Result<()> {
        let t0 = Instant::now();
        drop(
            self.text
                .session
                .run(ort::inputs!["token_ids" => &self.tokens])
                .map_err(ort_err("text_encoder"))?,
        );
        self.last_bare.text_us = us(t0);
        let t0 = Instant::now();
        drop(
            self.venc
                .session
                .run(ort::inputs!["frame" => &self.frame_in])
                .map_err(ort_err("vae_encoder"))?,
        );
        self.last_bare.encode_us = us(t0);
        let t0 = Instant::now();
        for _ in 0..self.ts.len() - 1 {
            drop(
                self.dit
                    .session
                    .run(ort::inputs![
                        "latent" => &self.latent,
                        "timestep" => &self.timestep,
                        "text_emb" => &self.text_emb,
                        "cond_latent" => &self.cond
                    ])
                    .map_err(ort_err("dit"))?,
            );
        }
        self.last_bare.denoise_us = us(t0);
        let t0 = Instant::now();
        self.run_decoder()?;
        self.last_bare.decode_us = us(t0);
        let t0 = Instant::now();
        self.extractor.bare_runs(self.frames.extract_tensor().1)?;
        self.last_bare.extract_us = us(t0);
        Ok(())
    }
}
