#!/usr/bin/env python3
"""Generates the small ONNX test models under models/test/ with the `onnx` helper API.

These are *test* models, not the ImagineUAV networks: they satisfy the model contract of
docs/models.md with tiny dimensions so that the ONNX Runtime plumbing, the sampler, the action
extraction and the contract check can be tested against values known in closed form.
Deterministic: running it again rewrites byte-identical files.

    .venv/bin/python scripts/gen_test_models.py

Test dimensions (the contract parameters of `ContractParams::test_small()` in inference/src/contract.rs):
    vocabulary V = 64, text embedding D = 8, latent channels C = 4, latent frames T = 3,
    latent spatial H = W = 4, frame size S = 16, decoded frames F = 9, extractor window 5.
"""
import os
import onnx
from onnx import TensorProto, helper, numpy_helper
import numpy as np

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "models", "test")

V, D, C, T, H, W, S, F, WIN = 64, 8, 4, 3, 4, 4, 16, 9, 5
HEAVY = False  # bench models: add real compute (convolutions) to the denoiser and the extractor
FLOAT, INT64 = TensorProto.FLOAT, TensorProto.INT64


def finish(nodes, name, inputs, outputs, inits=()):
    g = helper.make_graph(nodes, name, inputs, outputs, initializer=list(inits))
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)], producer_name="imagineuav-gen")
    m.ir_version = 8
    onnx.checker.check_model(m)
    return m


def const(name, arr):
    return numpy_helper.from_array(np.asarray(arr), name)


def affine_tanh():
    # y = tanh(x @ W + b), x: [N, 4] float32, W: [4, 3], b: [3]
    w = (np.arange(12, dtype=np.float32).reshape(4, 3) - 5.5) / 10.0
    b = np.array([0.1, -0.2, 0.3], dtype=np.float32)
    x = helper.make_tensor_value_info("x", FLOAT, ["N", 4])
    y = helper.make_tensor_value_info("y", FLOAT, ["N", 3])
    nodes = [
        helper.make_node("MatMul", ["x", "W"], ["xw"]),
        helper.make_node("Add", ["xw", "b"], ["z"]),
        helper.make_node("Tanh", ["z"], ["y"]),
    ]
    return finish(nodes, "affine_tanh", [x], [y], [const("W", w), const("b", b)])


def text_embedding_table():
    # E[v, d] = sin(0.37 v + 0.11 d) / 2: a closed form the tests recompute
    v = np.arange(V, dtype=np.float64)[:, None]
    d = np.arange(D, dtype=np.float64)[None, :]
    return (np.sin(0.37 * v + 0.11 * d) / 2.0).astype(np.float32)


def text_encoder(out_name="text_emb", in_dtype=INT64):
    # token_ids int64 [1, L] -> text_emb f32 [1, L, D] = E[token_ids]
    ids = helper.make_tensor_value_info("token_ids", in_dtype, [1, "L"])
    emb = helper.make_tensor_value_info(out_name, FLOAT, [1, "L", D])
    nodes = [helper.make_node("Gather", ["E", "token_ids"], [out_name], axis=0)]
    return finish(nodes, "text_encoder", [ids], [emb], [const("E", text_embedding_table())])


def vae_encoder():
    # frame f32 [1, 3, S, S] -> cond_latent f32 [1, C, 1, H, W]:
    # channels 0..2 = box average over (S/H)x(S/W) blocks, channel 3 = mean of those three,
    # repeated C / 4 times.
    k = S // H
    fr = helper.make_tensor_value_info("frame", FLOAT, [1, 3, S, S])
    out = helper.make_tensor_value_info("cond_latent", FLOAT, [1, C, 1, H, W])
    nodes = [
        helper.make_node("AveragePool", ["frame"], ["pooled"], kernel_shape=[k, k], strides=[k, k]),
        helper.make_node("ReduceMean", ["pooled"], ["gray"], axes=[1], keepdims=1),
        helper.make_node("Concat", ["pooled", "gray"], ["lat4"], axis=1),
        helper.make_node("Unsqueeze", ["lat4", "ax2"], ["cond_latent"]),
    ]
    inits = [const("ax2", np.array([2], np.int64))]
    if C > 4:
        # C / 4 copies of the four channels
        nodes[-1] = helper.make_node("Tile", ["lat4", "reps"], ["latc"])
        nodes.append(helper.make_node("Unsqueeze", ["latc", "ax2"], ["cond_latent"]))
        inits.append(const("reps", np.array([1, C // 4, 1, 1], np.int64)))
    return finish(nodes, "vae_encoder", [fr], [out], inits)


def dit(kind="exact", latent_dims=None):
    # Flow matching with straight paths: x_t = (1 - t) x0 + t eps, velocity v = eps - x0.
    # The test denoiser knows the clean latent in closed form, x0 = cond_latent + mean(text_emb)
    # (broadcast over latent frames), and returns the exact velocity v = (x_t - x0) / t, so an
    # Euler sampler from t = 1 to t = 0 lands exactly on x0 whatever the noise.
    latent_dims = latent_dims or (1, C, T, H, W)
    lat = helper.make_tensor_value_info("latent", FLOAT, list(latent_dims))
    ts = helper.make_tensor_value_info("timestep", FLOAT, [1])
    te = helper.make_tensor_value_info("text_emb", FLOAT, [1, "L", D])
    cl = helper.make_tensor_value_info("cond_latent", FLOAT, [1, C, 1, H, W])
    vel = helper.make_tensor_value_info("velocity", FLOAT, list(latent_dims))
    inits = []
    if kind == "passthrough":
        # only for the contract-violation models: shapes must load in ONNX Runtime, nothing else
        nodes = [helper.make_node("Identity", ["latent"], ["velocity"])]
        return finish(nodes, "dit_" + kind, [lat, ts, te, cl], [vel])
    nodes = [
        helper.make_node("ReduceMean", ["text_emb"], ["tm"], keepdims=0),
        helper.make_node("Add", ["cond_latent", "tm"], ["x0"]),
        helper.make_node("Sub", ["latent", "x0"], ["diff"]),
    ]
    if kind == "exact" and HEAVY:
        # + 0 * mean(conv3d(latent)): a 16->16 3x3x3 convolution per step, so that the model's own
        # compute dominates as in the real DiT; the velocity stays exact
        rng = np.random.default_rng(0)
        inits += [const("k3", (rng.standard_normal((C, C, 3, 3, 3)) * 0.05).astype(np.float32)),
                  const("zero", np.array(0.0, np.float32))]
        nodes += [
            helper.make_node("Conv", ["latent", "k3"], ["conv"], pads=[1] * 6),
            helper.make_node("ReduceMean", ["conv"], ["cm"], keepdims=0),
            helper.make_node("Mul", ["cm", "zero"], ["cz"]),
            helper.make_node("Div", ["diff", "timestep"], ["v0"]),
            helper.make_node("Add", ["v0", "cz"], ["velocity"]),
        ]
    elif kind == "exact":
        nodes.append(helper.make_node("Div", ["diff", "timestep"], ["velocity"]))
    elif kind == "nan":
        # sqrt of a strictly negative number: every element NaN
        nodes += [
            helper.make_node("Div", ["diff", "timestep"], ["v0"]),
            helper.make_node("Abs", ["v0"], ["a"]),
            helper.make_node("Neg", ["a"], ["na"]),
            helper.make_node("Sub", ["na", "one"], ["neg"]),
            helper.make_node("Sqrt", ["neg"], ["velocity"]),
        ]
        inits = [const("one", np.array(1.0, np.float32))]
    return finish(nodes, "dit_" + kind, [lat, ts, te, cl], [vel], inits)


def vae_decoder(kind="closed_form"):
    # latent f32 [1, C, T, H, W] -> frames f32 [1, F, 3, S, S] in [-1, 1], frame-major:
    # channels 0..2, nearest resize to (F, S, S), tanh, then the Transpose [1, 3, F, S, S] ->
    # [1, F, 3, S, S] that a channel-major video VAE is exported with (the contract).
    lat = helper.make_tensor_value_info("latent", FLOAT, [1, C, T, H, W])
    fr = helper.make_tensor_value_info("frames", FLOAT, [1, F, 3, S, S])
    nodes = [
        helper.make_node("Slice", ["latent", "s0", "s1", "sax"], ["rgb"]),
        helper.make_node("Resize", ["rgb", "", "", "sizes"], ["big"], mode="nearest"),
        helper.make_node("Tanh", ["big"], ["channel_major"]),
        helper.make_node("Transpose", ["channel_major"], ["frames"], perm=[0, 2, 1, 3, 4]),
    ]
    if kind == "nan":
        # every frame value NaN: sqrt(-1 - |x|)
        nodes[-1] = helper.make_node("Transpose", ["channel_major"], ["cm_t"], perm=[0, 2, 1, 3, 4])
        nodes += [
            helper.make_node("Abs", ["cm_t"], ["a"]),
            helper.make_node("Neg", ["a"], ["na"]),
            helper.make_node("Sub", ["na", "one"], ["neg"]),
            helper.make_node("Sqrt", ["neg"], ["frames"]),
        ]
    inits = [
        const("s0", np.array([0], np.int64)), const("s1", np.array([3], np.int64)),
        const("sax", np.array([1], np.int64)), const("sizes", np.array([1, 3, F, S, S], np.int64)),
    ]
    if kind == "nan":
        inits.append(const("one", np.array(1.0, np.float32)))
    return finish(nodes, "vae_decoder" + ("" if kind == "closed_form" else "_" + kind), [lat], [fr], inits)


def action_extractor():
    # ANALYTIC: clip f32 [1, WIN, 3, S, S] -> rel_pose f32 [1, WIN-1, 6], confidence f32 [1, WIN-1].
    # Frame k >= 1 of the window carries the motion from frame k-1 to frame k in its first row:
    #   rel_pose[0, k-1, j] = 0.5 * clip[0, k, 0, 0, j]      (j = 0..5: dp_xyz m, dr rotation vector rad)
    #   confidence[0, k-1]  = (clip[0, k, 1, 0, 0] + 1) / 2
    clip = helper.make_tensor_value_info("clip", FLOAT, [1, WIN, 3, S, S])
    rp = helper.make_tensor_value_info("rel_pose", FLOAT, [1, WIN - 1, 6])
    cf = helper.make_tensor_value_info("confidence", FLOAT, [1, WIN - 1])
    i64 = lambda v: np.array(v, np.int64)
    nodes = [
        # [1, WIN-1, 1, 1, 6] = clip[:, 1:, 0:1, 0:1, 0:6]
        helper.make_node("Slice", ["clip", "p_st", "p_en", "p_ax"], ["pr"]),
        helper.make_node("Reshape", ["pr", "p_shape"], ["pr3"]),
        helper.make_node("Mul", ["pr3", "half"], ["rel_pose"]),
        helper.make_node("Slice", ["clip", "c_st", "c_en", "p_ax"], ["cr"]),
        helper.make_node("Reshape", ["cr", "c_shape"], ["cr2"]),
        helper.make_node("Add", ["cr2", "one"], ["cp1"]),
        helper.make_node("Mul", ["cp1", "half"], ["confidence"]),
    ]
    inits = [
        const("p_st", i64([1, 0, 0, 0])), const("p_en", i64([WIN, 1, 1, 6])), const("p_ax", i64([1, 2, 3, 4])),
        const("p_shape", i64([1, WIN - 1, 6])),
        const("c_st", i64([1, 1, 0, 0])), const("c_en", i64([WIN, 2, 1, 1])), const("c_shape", i64([1, WIN - 1])),
        const("half", np.array(0.5, np.float32)), const("one", np.array(1.0, np.float32)),
    ]
    if HEAVY:
        # + 0 * mean(conv2d(window as [1, 3 WIN, S, S])): 3x3 convolution to 8 channels per window
        rng = np.random.default_rng(1)
        nodes[2] = helper.make_node("Mul", ["pr3", "half"], ["rel0"])
        nodes += [
            helper.make_node("Reshape", ["clip", "flat_shape"], ["flat"]),
            helper.make_node("Conv", ["flat", "k2"], ["conv"], pads=[1] * 4),
            helper.make_node("ReduceMean", ["conv"], ["cm"], keepdims=0),
            helper.make_node("Mul", ["cm", "zero"], ["cz"]),
            helper.make_node("Add", ["rel0", "cz"], ["rel_pose"]),
        ]
        inits += [const("flat_shape", i64([1, 3 * WIN, S, S])),
                  const("k2", (rng.standard_normal((8, 3 * WIN, 3, 3)) * 0.05).astype(np.float32)),
                  const("zero", np.array(0.0, np.float32))]
    return finish(nodes, "action_extractor", [clip], [rp, cf], inits)


MODELS = [
    ("affine_tanh", affine_tanh),
    ("text_encoder", text_encoder),
    ("vae_encoder", vae_encoder),
    ("dit", dit),
    ("vae_decoder", vae_decoder),
    ("action_extractor", action_extractor),
    # a denoiser whose output is NaN everywhere (the worker must never publish its result)
    ("dit_nan", lambda: dit("nan")),
    # a decoder whose clip is NaN everywhere (the extractor's NaN output is blamed on it)
    ("vae_decoder_nan", lambda: vae_decoder("nan")),
    # contract violations, one each; the loader must name model, tensor, expected and found
    ("bad_name_text_encoder", lambda: text_encoder(out_name="embedding")),
    ("bad_dtype_text_encoder", lambda: text_encoder(in_dtype=TensorProto.INT32)),
    ("bad_rank_dit", lambda: dit("passthrough", latent_dims=(1, C, T, H * W))),
    ("bad_dim_dit", lambda: dit("passthrough", latent_dims=(1, C + 1, T, H, W))),
]


# The bench set (models/test/bench/, `ContractParams::bench()`): the same closed forms at
# 256 x 256, 17 frames, a 16 x 5 x 32 x 32 latent, with convolutions so that model compute
# dominates; used to measure the pipeline's overhead over bare `session.run`.
BENCH_DIMS = dict(V=64, D=64, C=16, T=5, H=32, W=32, S=256, F=17, WIN=8, HEAVY=True)
BENCH = ["text_encoder", "vae_encoder", "dit", "vae_decoder", "action_extractor"]


def main():
    os.makedirs(OUT, exist_ok=True)
    for name, fn in MODELS:
        path = os.path.join(OUT, name + ".onnx")
        onnx.save(fn(), path)
        print("wrote", os.path.relpath(path))
    globals().update(BENCH_DIMS)
    os.makedirs(os.path.join(OUT, "bench"), exist_ok=True)
    for name, fn in MODELS:
        if name in BENCH:
            path = os.path.join(OUT, "bench", name + ".onnx")
            onnx.save(fn(), path)
            print("wrote", os.path.relpath(path))


if __name__ == "__main__":
    main()
