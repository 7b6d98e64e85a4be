"""DSVB+ with the supervised warm start, scored on the Test split after each stage and along the way.

    python benchmarks/warm_start_trace.py                       # docs/examples/arm.csv
    python benchmarks/warm_start_trace.py --data T --columns T.toml --source a b --target c
        [--joint-share 0.25] [--joint-lr 1e-4] [--nll 0.01/1/1] [--every N] [--preset fast] [--seed 0]

`--nll E/P/D` weighs the warm start's likelihood terms (encoder std, prior, decoder) beside its squared
error (``DSVBPlan.supervised_nll``); `--every N` scores the model every N epochs of either stage. Prints
``after warm start`` and ``after joint`` lines with the source and target RMSE (physical units of the
first state group) and the wall time so far: where the supervised fit stands, and what the joint stage
does to it.
"""

from __future__ import annotations

import sys
import time

import torch
from time_to_model import DSVB_PLUS, method_settings, parser, prepare_run, with_defaults


def main(argv=None) -> None:
    p = parser(__doc__.split("\n")[0])
    p.add_argument("--joint-share", type=float, default=0.25)
    p.add_argument("--joint-lr", type=float, default=None, help="default: TrainConfig's")
    p.add_argument("--nll", default=None, metavar="E/P/D", help="default: DSVBPlan.supervised_nll")
    p.add_argument("--every", type=int, default=0, metavar="N")
    a = with_defaults(p.parse_args(argv))
    if a.threads:
        torch.set_num_threads(a.threads)
    import dsvb_pyro.training.stages as stages
    from dsvb_pyro.estimator import Estimator
    from dsvb_pyro.training.dsvb_plan import DSVBPlan

    if a.nll:
        DSVBPlan.supervised_nll = tuple(float(v) for v in a.nll.split("/"))
    prep, where = prepare_run(a)
    group = next(iter(prep.dataset.state_groups))
    # the recommended DSVB+'s settings under the command's --set; the warm start and its share always
    over = {**method_settings(DSVB_PLUS[1], a), "warm_start": True, "joint_share": a.joint_share}
    if a.joint_lr is not None:
        over["joint_lr"] = a.joint_lr
    est = Estimator("dsvb+-gru", preset=prep.preset, seed=a.seed, device=a.device, train=over)
    print(f"data: {where}; preset {a.preset}, seed {a.seed}; {over}; nll weights {DSVBPlan.supervised_nll}")

    def score(what: str) -> None:
        m = est.evaluate()
        key = f"rmse_{group}_phys" if f"rmse_{group}_phys" in m["target"] else "rmse"
        unit = m["target"].get(f"unit_{group}", "scaled")
        print(
            f"{what} ({time.perf_counter() - t0:.0f} s): source {m['source'][key]:.4f} {unit}, "
            f"target {m['target'][key]:.4f} {unit}",
            flush=True,
        )

    names = iter(("after warm start", "after joint"))
    fit = stages.fit

    def traced(plan, *args, **kw):  # each stage's end, scored before the next begins
        state = fit(plan, *args, **kw)
        score(f"{next(names)}, {state.epoch} epochs")
        return state

    def on_epoch(record):
        if a.every and record["epoch"] % a.every == 0:
            score(f"  epoch {record['epoch']}")

    stages.fit = traced
    t0 = time.perf_counter()
    try:
        est.fit(prep, progress=False, on_epoch=on_epoch)
    finally:
        stages.fit = fit


if __name__ == "__main__":
    sys.exit(main())
