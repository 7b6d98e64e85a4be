"""Time from `fit` to a usable model: the GRU and the recommended DSVB+, one after the other in one process.

    python benchmarks/time_to_model.py                        # docs/examples/arm.csv (the arm-like table)
    python benchmarks/time_to_model.py --scenario 1           # the simulated finger, scenario 1
    python benchmarks/time_to_model.py --data T.csv --columns T.toml --source a b --target c
        [--preset fast] [--seed 0] [--threads 2] [--device cpu] [--window 8s --stride 1s]
        [--set NAME=VALUE ...] [--lever NAME=VALUE[,NAME=VALUE...] ...] [--plain]

`--lever NAME=VALUE[,NAME=VALUE...]` (repeatable) trains DSVB+ once more with those training or model
settings (e.g. ``adv_every=4``, ``disc_hidden=32``, ``batch_size=256,min_source_batches=300``) and prints
``lever ...: wall X.XX of dsvb+'s``: what each lever buys against DSVB+ as it is, in the same process.

`--plain` trains DSVB+ once more on the plain recursion (``DSVB_BACKEND=plain``: the autograd loop over
``VRNN.step``, no fused Functions, no compiled loops) and prints ``ratio dsvb+ plain/fused wall``: what
the fast path buys end to end.

Each method trains with its own default stopping rule (the preset's), on the same prepared windows
and the same torch threads. For each it prints the wall time of training, the optimiser steps, the
steps per second and the RMSE on the validation windows (scaled units; where the preset holds some
out) and on the target Test split (physical units of the first state group). The last line is

    ratio dsvb+/gru wall: X.XX (dsvb+ A s, gru B s; target rmse dsvb+ C, gru D)
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
ARM = dict(
    data=ROOT / "docs/examples/arm.csv",
    columns=ROOT / "docs/examples/arm.toml",
    source=["free_12", "free_23", "free_13"],
    target=["load_12", "load_23", "load_13"],
    window="8s",
    stride="1s",
)
#: The recommended DSVB+ (README): labels supervise the encoder mean with alpha 100.
DSVB_PLUS = ("dsvb+-gru", {"posterior_label_weight": 100.0})


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def parser(description: str = __doc__.split("\n")[0]) -> argparse.ArgumentParser:
    """The data, preset and training options (benchmarks/stability.py adds its own to them)."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--data", type=Path)
    p.add_argument("--columns", type=Path)
    p.add_argument("--source", nargs="+")
    p.add_argument("--target", nargs="+")
    p.add_argument(
        "--scenario", type=int, choices=(1, 2, 3, 4), help="the simulated finger's scenario instead of a table"
    )
    p.add_argument("--window")
    p.add_argument("--stride")
    p.add_argument("--preset", default="fast")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    p.add_argument("--device", default="cpu")
    p.add_argument(
        "--set", action="append", default=[], metavar="NAME=VALUE", help="a training or model setting for every method"
    )
    return p


def method_settings(over: dict, a: argparse.Namespace) -> dict:
    """A method's own training settings (dsvb+'s alpha) with the command's `--set` training settings over them:
    the user's win, as they do in `experiment` (a method's own settings override the preset's, so the user's
    must come in with them)."""
    from dsvb_pyro.config import parse_settings, split_settings

    given = split_settings(parse_settings(a.set))["train"]
    for k in sorted(set(over) & set(given)):
        print(f"note: --set {k}={given[k]} replaces the method's {k}={over[k]}", flush=True)
    return {**over, **given}


def with_defaults(a: argparse.Namespace) -> argparse.Namespace:
    """The arm-like table's data and windows where neither a table nor a scenario is named."""
    if a.scenario is None and a.data is None:
        for k, v in ARM.items():
            if getattr(a, k) is None:
                setattr(a, k, v)
    return a


def parse(argv=None) -> argparse.Namespace:
    p = parser()
    p.add_argument(
        "--lever",
        action="append",
        default=[],
        metavar="NAME=VALUE[,...]",
        help="DSVB+ once more with these training or model settings (repeatable)",
    )
    p.add_argument("--plain", action="store_true", help="DSVB+ once more on the plain recursion (DSVB_BACKEND=plain)")
    return with_defaults(p.parse_args(argv))


def prepare_run(a):
    from dsvb_pyro.config import get_preset, parse_settings, split_settings, with_overrides
    from dsvb_pyro.data.columns import ColumnMapping
    from dsvb_pyro.data.io import load_dataset
    from dsvb_pyro.data.requests import WindowRequest, window_overrides
    from dsvb_pyro.data.scenarios import custom_scenario, get_scenario
    from dsvb_pyro.data.simulator import default_data_dir, ensure_simulated
    from dsvb_pyro.training.pipeline import prepare

    preset = get_preset(a.preset)
    if a.scenario is not None:
        d = preset.data
        out = ROOT / default_data_dir(d.train_len, d.test_len)
        dataset = ensure_simulated(out, seed=d.sim_seed, train_len=d.train_len, test_len=d.test_len, progress=False)
        scenario, where = get_scenario(a.scenario), f"simulated finger ({out}), scenario {a.scenario}"
    else:
        mapping = ColumnMapping.from_toml(a.columns) if a.columns else None
        dataset = load_dataset(a.data, mapping)
        scenario, where = custom_scenario(a.source, a.target), f"{a.data}: {'+'.join(a.source)} -> {'+'.join(a.target)}"
    sets = split_settings(parse_settings(a.set))  # training and model settings alike
    over = {**window_overrides(WindowRequest(a.window, a.stride), dataset, scenario.configurations), **sets["train"]}
    return prepare(dataset, scenario, with_overrides(preset, train=over, model=sets["model"])), where


def lever_settings(spec: str) -> dict:
    """`"batch_size=256,disc_hidden=32"` -> {"train": {...}, "model": {...}}, typed as the settings they name."""
    from dsvb_pyro.experiments.presets import parse_overrides, split_overrides

    return split_overrides(parse_overrides([item for item in spec.split(",") if item.strip()]))


def first_group_rmse(m: dict, prep) -> tuple[float, float, str]:
    """(source, target) RMSE of an evaluation `m` (``evaluation.point.evaluate``) in the first state group's
    physical units, and that unit; the scaled RMSE of all states where the group's states share no unit."""
    group = next(iter(prep.dataset.state_groups))
    key = f"rmse_{group}_phys" if f"rmse_{group}_phys" in m["target"] else "rmse"
    return m["source"][key], m["target"][key], m["target"].get(f"unit_{group}", "scaled")


def train(
    label: str, train_over: dict, prep, seed: int, device: str, model_over: dict | None = None, fused: bool = True
) -> dict:
    """Train `label` on `prep` and time it; `fused=False`: on the plain recursion (``DSVB_BACKEND=plain``)."""
    import dataclasses

    from dsvb_pyro.config import with_overrides
    from dsvb_pyro.estimator import Estimator
    from dsvb_pyro.models.backend import BACKEND_ENV

    if model_over:  # other networks on the same windows
        prep = dataclasses.replace(prep, preset=with_overrides(prep.preset, model=model_over))
    est = Estimator(label, preset=prep.preset, seed=seed, device=device, train=train_over)
    before = os.environ.get(BACKEND_ENV)
    if not fused:
        os.environ[BACKEND_ENV] = "plain"
    try:
        t0 = time.perf_counter()
        est.fit(prep, progress=False)
        wall = time.perf_counter() - t0
    finally:
        if before is None:
            os.environ.pop(BACKEND_ENV, None)
        else:
            os.environ[BACKEND_ENV] = before
    steps = est.meta["cost"]["steps"]  # the optimiser steps of every stage
    val = [r["val_rmse"] for r in est.fit_state.history if "val_rmse" in r]
    source, target, unit = first_group_rmse(est.evaluate(), prep)
    return {
        "label": label,
        "wall": wall,
        "steps": steps,
        "epochs": est.meta["epochs_completed"],
        "best_epoch": est.meta["best_epoch"],
        "val": min(val) if val else None,
        "source": source,
        "target": target,
        "unit": unit,
        "domain_gap": est.domain_gap()["accuracy"],  # after the clock: not part of the training time
    }


def show(r: dict) -> None:
    steps = f"{r['steps']} steps, {r['steps'] / r['wall']:.2f} steps/s" if r["steps"] else "steps n/a"
    val = f"{r['val']:.4f}" if r["val"] is not None else "n/a (no validation windows)"
    print(
        f"{r['label']:>10}: {r['wall']:7.1f} s, {r['epochs']} epochs (best {r['best_epoch']}), {steps}; "
        f"validation rmse (scaled) {val}; source rmse {r['source']:.4f} {r['unit']}, target {r['target']:.4f} "
        f"{r['unit']}",
        flush=True,
    )


def main(argv=None) -> None:
    a = parse(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    load = os.getloadavg()
    from dsvb_pyro.models.native import native_loops, native_status

    native_loops()  # built (announced) or loaded before any timing
    prep, where = prepare_run(a)
    t = prep.preset.train
    stopping = f"patience {t.patience} on {t.val_share} held out" if t.patience else "none (a fixed budget)"
    print(
        f"machine: {_cpu()}, {os.cpu_count()} cores, torch {torch.__version__}, threads {torch.get_num_threads()}, "
        f"device {a.device}, load average {load[0]:.2f}; compiled step loops "
        f"{'loaded' if native_status()['loaded'] else 'unavailable: ' + str(native_status()['error'])[:80]}"
    )
    print(
        f"data: {where}; preset {a.preset}, seed {a.seed}; windows {prep.windows.n_source} source, "
        f"{prep.windows.n_target} target, length {t.seq_len}, stride {t.stride}; "
        f"stopping: {stopping}",
        flush=True,
    )
    gru = train("gru", {}, prep, a.seed, a.device)
    show(gru)
    plus_over = method_settings(DSVB_PLUS[1], a)
    plus = train(DSVB_PLUS[0], plus_over, prep, a.seed, a.device)
    plus["label"] = "dsvb+"
    show(plus)
    for spec in a.lever:
        over = lever_settings(spec)
        lever = train(DSVB_PLUS[0], {**plus_over, **over["train"]}, prep, a.seed, a.device, over["model"])
        lever["label"] = "dsvb+ " + spec
        show(lever)
        print(
            f"lever {spec}: wall {lever['wall'] / plus['wall']:.2f} of dsvb+'s, {lever['wall'] / gru['wall']:.2f} "
            f"of the gru's; steps {lever['steps']} against {plus['steps']}; target rmse {lever['target']:.4g} "
            f"against {plus['target']:.4g}",
            flush=True,
        )
    if a.plain:
        plain = train(DSVB_PLUS[0], plus_over, prep, a.seed, a.device, fused=False)
        plain["label"] = "dsvb+ plain"
        show(plain)
        print(f"ratio dsvb+ plain/fused wall: {plain['wall'] / plus['wall']:.2f}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print(
        f"ratio dsvb+/gru wall: {plus['wall'] / gru['wall']:.2f} (dsvb+ {plus['wall']:.0f} s, gru {gru['wall']:.0f} s; "
        f"target rmse dsvb+ {plus['target']:.4g}, gru {gru['target']:.4g})"
    )


if __name__ == "__main__":
    sys.exit(main())
