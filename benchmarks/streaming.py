"""Per-sample latency of the estimator on the robot: StateEstimator, and the exported TorchScript and ONNX files.

    python benchmarks/streaming.py [--checkpoint DIR] [--steps 3000] [--particles N]

Without --checkpoint: a DSVB-GRU with the paper's sizes (hidden 128, ModelConfig())
and random weights, on the PSF layout (2 measurements, 22 states); latency does
not depend on the weights. One CPU thread (torch.set_num_threads(1)). Prints the
median, 90th and 99th percentile of the wall time of one step (raw measurement in,
physical mean and std out), against the 100 ms sample period: of
``StateEstimator.step``, then (mean path) of the one-step module ``export`` writes, traced
to TorchScript and, where onnxruntime is installed, exported to ONNX and run there,
with the ratio of each to the StateEstimator measured in the same run.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
import torch


def build_estimator(args):
    from dsvb_pyro.streaming import StateEstimator

    if args.checkpoint:
        return StateEstimator(args.checkpoint, particles=args.particles), "checkpoint " + str(args.checkpoint)
    from dsvb_pyro.config import ModelConfig
    from dsvb_pyro.data.scaling import MinMaxScaler, Scalers
    from dsvb_pyro.models.dsvb import DSVB

    torch.manual_seed(0)
    cfg = ModelConfig(rnn=args.rnn)
    net = DSVB(2, 22, cfg)
    rng = np.random.default_rng(0)
    scalers = Scalers(
        MinMaxScaler(clip=True).fit(rng.uniform(0, 100, (50, 2))),
        MinMaxScaler(clip=True).fit(rng.uniform(-5, 5, (50, 22))),
    )
    return StateEstimator.from_network(
        net.vrnn, scalers, particles=args.particles
    ), f"random DSVB-{args.rnn.upper()}, paper sizes (hidden {cfg.hidden})"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", help="a DSVB model folder (default: random weights at the paper's sizes)")
    p.add_argument("--steps", type=int, default=3000, help="timed steps (default 3000, 5 minutes of robot time)")
    p.add_argument("--warmup", type=int, default=200)
    p.add_argument(
        "--particles", type=int, default=None, help="particle mode with N sampled paths (default: mean path)"
    )
    p.add_argument("--rnn", choices=("gru", "lstm"), default="gru")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    est, what = build_estimator(args)
    rng = np.random.default_rng(1)
    lo, hi = est.y_scaler.data_min_, est.y_scaler.data_max_
    ys = lo + (hi - lo) * rng.uniform(size=(args.warmup + args.steps, est.n_y))
    for y in ys[: args.warmup]:
        est.step(y)
    times = np.empty(args.steps)
    for i, y in enumerate(ys[args.warmup :]):
        t0 = time.perf_counter()
        est.step(y)
        times[i] = time.perf_counter() - t0
    ms = times * 1e3
    mode = "mean path" if args.particles is None else f"{args.particles} particles"
    print(
        f"{what}; {mode}; torch {torch.__version__}, {args.threads} thread(s), "
        f"{platform.processor() or platform.machine()}"
    )
    print(
        f"per-sample latency over {args.steps} steps: median {np.median(ms):.3f} ms, "
        f"p90 {np.quantile(ms, 0.9):.3f} ms, "
        f"p99 {np.quantile(ms, 0.99):.3f} ms, max {ms.max():.3f} ms (sample period 100 ms)"
    )
    if args.particles is None:
        exported_latency(est, ys, args, np.median(ms))


def _timed(step, ys, warmup: int) -> np.ndarray:
    for y in ys[:warmup]:
        step(y)
    times = np.empty(len(ys) - warmup)
    for i, y in enumerate(ys[warmup:]):
        t0 = time.perf_counter()
        step(y)
        times[i] = time.perf_counter() - t0
    return times * 1e3


def exported_latency(est, ys, args, reference_ms: float) -> None:
    """The one-step module of ``export`` (models.onestep.OneStep) around the same network and scalers, as
    TorchScript and as ONNX in onnxruntime: per-sample latency and the ratio to StateEstimator.step."""
    import tempfile

    from dsvb_pyro.models.onestep import INPUTS, OUTPUTS, OneStep

    ys_s, xs_s = est.y_scaler, est.x_scaler
    groups = list(est._groups.values())
    step = OneStep(
        est.vrnn, ys_s.scale_, ys_s.min_, xs_s.scale_, xs_s.min_, est._std_factor, clip_y=ys_s.clip, groups=groups
    ).eval()
    example = step.example_inputs(1)
    _, _, ones, unseen = example
    with torch.no_grad():
        traced = torch.jit.trace(step, example, check_trace=False)
    state = {"s": step.initial_state(1)}

    def ts_step(y):
        with torch.no_grad():
            _, _, state["s"], _ = traced(torch.as_tensor(y[None], dtype=torch.float32), state["s"], ones, unseen)

    ms = _timed(ts_step, ys, args.warmup)
    print(
        f"TorchScript one-step file: median {np.median(ms):.3f} ms, p90 {np.quantile(ms, 0.9):.3f} ms; "
        f"ratio torchscript/state-estimator: {np.median(ms) / reference_ms:.2f}"
    )
    try:
        import onnxruntime as ort
    except ImportError:
        print("ONNX: onnxruntime not installed (pip install 'dsvb_pyro[deploy]')")
        return
    import warnings

    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        path = f"{tmp}/step.onnx"
        torch.onnx.export(
            step,
            example,
            path,
            input_names=list(INPUTS),
            output_names=list(OUTPUTS),
            dynamo=False,
            opset_version=17,
        )
        options = ort.SessionOptions()
        options.intra_op_num_threads = args.threads
        session = ort.InferenceSession(path, options)
    box = {"s": np.zeros((1, step.state_size), np.float32)}

    def onnx_step(y):
        feed = {"y": y[None].astype(np.float32), "state": box["s"], "scale": ones.numpy(), "observed": unseen.numpy()}
        _, _, box["s"], _ = session.run(None, feed)

    ms = _timed(onnx_step, ys, args.warmup)
    print(
        f"ONNX one-step file in onnxruntime: median {np.median(ms):.3f} ms, p90 {np.quantile(ms, 0.9):.3f} ms; "
        f"ratio onnx/state-estimator: {np.median(ms) / reference_ms:.2f}"
    )


if __name__ == "__main__":
    main()
