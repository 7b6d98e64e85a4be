"""What `export` does: a saved DSVB model as a one-step estimator file (TorchScript or ONNX), scalers inside,
with the names, units and sampling interval beside the weights."""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch

from ..data.schema import DataError
from ..estimator import Estimator
from ..evaluation.model_folders import find_model
from ..files.atomic import atomic_write
from ..models.onestep import CARRY_HALF_LIFE, INPUTS, OUTPUTS, OneStep
from ..runs.outputs import refuse_inputs_as_outputs

FORMATS = ("torchscript", "onnx")
METADATA = "dsvb_pyro.json"


@dataclass
class ExportResult:
    out: Path
    format: str
    model: Path
    label: str
    metadata: dict


def one_step(est: Estimator, carry_half_life: float = CARRY_HALF_LIFE) -> OneStep:
    if not est.has_posterior:
        raise DataError(
            f"export needs a DSVB model (a state posterior to filter with); {est.label} is a point-estimate "
            "baseline: export a dsvb or dsvb+ model"
        )
    ys, xs = est.scalers
    wrap = (ys.wrap_centre_, ys.wrap_period_) if ys.wrap_period_ is not None else None
    return OneStep(
        est.net.vrnn.cpu(),
        ys.scale_,
        ys.min_,
        xs.scale_,
        xs.min_,
        est.std_scale,
        clip_y=ys.clip,
        wrap=wrap,
        groups=list(est.state_groups.values()) or None,  # pooled as StateEstimator pools: by group, or all as one
        offset_half_life=carry_half_life,
    ).eval()


def metadata(est: Estimator, step: OneStep) -> dict:
    return {
        "format": "dsvb_pyro.onestep/1",
        "method": est.label,
        "measurements": list(est.measurement_names),
        "measurement_units": list(est.measurement_units),
        "states": list(est.state_names),
        "state_units": list(est.state_units),
        "state_size": step.state_size,
        "sampling_interval_s": est.meta.get("sampling_interval_s"),
        "carry_half_life_rows": step.offset_half_life,
        "state_groups": {g: list(idx) for g, idx in est.state_groups.items()},  # the carry is learned per group
        "inputs": {
            "y": ["batch", len(est.measurement_names)],
            "state": ["batch", step.state_size],
            "scale": ["batch", len(est.state_names)],
            "observed": ["batch", len(est.state_names)],
        },
        "outputs": {
            "mean": ["batch", len(est.state_names)],
            "std": ["batch", len(est.state_names)],
            "new_state": ["batch", step.state_size],
            "valid": ["batch"],
        },
        "initial_state": "zeros",
        "scale": "the multiplier of each state's std: ones, or an interval scale kept online",
        "observed": "a state label where the row has one, NaN elsewhere",
        "valid": "1 where the measurements are finite and plausible; 0: mean and std NaN, state carried over",
        "wrap": {  # the angles moved by whole turns to within half a turn of their centre, inside the step
            name: {"centre": float(c), "period": float(p)}
            for name, c, p in zip(est.measurement_names, step.wrap_centre[0].tolist(), step.wrap_period[0].tolist())
            if p > 0
        },
    }


def export(est: Estimator, out: Path, fmt: str, carry_half_life: float = CARRY_HALF_LIFE) -> dict:
    """Write `est`'s one-step estimator to `out` in `fmt`; returns its metadata."""
    if fmt not in FORMATS:
        raise DataError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    step = one_step(est, carry_half_life)
    meta = metadata(est, step)
    example = step.example_inputs(1)
    out = Path(out)
    with torch.no_grad(), atomic_write(out) as tmp:
        if fmt == "torchscript":
            traced = torch.jit.trace(step, example, check_trace=False)
            torch.jit.save(traced, str(tmp), _extra_files={METADATA: json.dumps(meta)})
        else:
            try:
                import onnx
            except ImportError:
                raise DataError("--format onnx needs the onnx package: pip install 'dsvb_pyro[deploy]'") from None
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                torch.onnx.export(
                    step,
                    example,
                    str(tmp),
                    input_names=list(INPUTS),
                    output_names=list(OUTPUTS),
                    dynamic_axes={name: {0: "batch"} for name in (*INPUTS, *OUTPUTS)},
                    dynamo=False,
                    opset_version=17,
                )
            model = onnx.load(str(tmp))
            entry = model.metadata_props.add()
            entry.key, entry.value = METADATA, json.dumps(meta)
            onnx.save(model, str(tmp))
    return meta


@dataclass
class ExportRequest:
    """Which model to export where: the options of `python -m dsvb_pyro.export`, one field each."""

    model: Path  # a model folder (or its model.pt)
    out: Path  # the exported file
    format: str = "torchscript"  # or onnx
    overwrite: bool = False
    carry_half_life: float = CARRY_HALF_LIFE  # rows over which a label's correction halves, at the shortest


def run(req: ExportRequest) -> ExportResult:
    out = Path(req.out)
    if out.exists() and not req.overwrite:
        raise DataError(f"--out {out} exists: pass --overwrite to replace it, or choose another name")
    if out.exists() and out.is_dir():
        raise DataError(f"--out {out}: is a folder; give a file name (step.pt, step.onnx)")
    model_dir = find_model(req.model)
    refuse_inputs_as_outputs([out], {model_dir / "model.pt": "the model being exported"})
    est = Estimator.load(model_dir)
    meta = export(est, out, req.format, req.carry_half_life)
    return ExportResult(out, req.format, model_dir, est.label, meta)
