"""The model to deploy: every trained model scored on labelled target seconds that none of them trained on.

The seconds are the even 1-s blocks of the held-out labelled seconds (``data/labelling``: the odd ones
set the intervals, so that the choice does not bias them). Per state group, each model's RMSE on
them; the choice is the model with the lowest geometric mean over the groups of its RMSE over the
best RMSE of that group. Intervals are percentile intervals of a bootstrap over the blocks (whole
seconds, not samples: neighbouring samples share their errors).
"""

from __future__ import annotations

import numpy as np

from ..data.schema import DataError
from .target_intervals import held_out_residuals

FILE = "deploy.json"  # in the run folder: the choice, read by the commands given the run folder
BOOTSTRAP = 1000


def choose_deploy(models: dict, dataset, spans: dict, block_s: float = 1.0, seed: int = 0) -> dict:
    """Score every model of `models` ({label: fitted Estimator}) on the labelled seconds `spans`.

    Parameters
    ----------
    models : dict
        {label: fitted Estimator}, all of one scenario and one set of states.
    dataset : RobotDataset
        Holds the Train recordings `spans` names, with their labels.
    spans : dict
        {target configuration: [(first, last) seconds]}: labels no model trained on.
    block_s : float
        The blocks the bootstrap resamples.
    seed : int
        Seed of the bootstrap.

    Returns
    -------
    dict
        ``{"method", "runner_up", "ratio_to_runner_up": [ratio, lo, hi], "rmse": {label: {group: [rmse, lo,
        hi]}}, "score": {label: geometric-mean ratio to the best}, "units": {group: unit}, "labelled": {group: n},
        "blocks": n, "seconds": spans}``.
    """
    if not models:
        raise DataError("choose_deploy: no model to choose from")
    errors = {
        label: {g: (err**2, block) for g, (err, _, block) in held_out_residuals(est, dataset, spans, block_s).items()}
        for label, est in models.items()
    }
    groups = sorted(set.intersection(*(set(e) for e in errors.values())))
    if not groups:
        raise DataError("choose_deploy: no labelled state in the held-out seconds to choose on")
    first = next(iter(errors.values()))
    blocks = np.unique(np.concatenate([first[g][1] for g in groups]))
    rng = np.random.default_rng([seed, 7])
    draws = rng.choice(blocks, size=(BOOTSTRAP, len(blocks)), replace=True)

    def rmse_draws(sq, blk):
        # per draw, the RMSE over the drawn blocks (a block drawn twice counts twice)
        sums = {b: (sq[blk == b].sum(), int((blk == b).sum())) for b in blocks}
        tot = np.array([[sums[b][0] for b in row] for row in draws]).sum(1)
        cnt = np.array([[sums[b][1] for b in row] for row in draws]).sum(1)
        return np.sqrt(tot / np.maximum(cnt, 1))

    rmse, boot = {}, {}
    for label, e in errors.items():
        rmse[label], boot[label] = {}, {}
        for g in groups:
            sq, blk = e[g]
            boot[label][g] = rmse_draws(sq, blk)
            r = float(np.sqrt(sq.mean()))
            lo, hi = np.percentile(boot[label][g], [2.5, 97.5])
            rmse[label][g] = [r, float(lo), float(hi)]
    best = {g: min(rmse[label][g][0] for label in models) for g in groups}
    score = {
        label: float(np.exp(np.mean([np.log(rmse[label][g][0] / best[g]) for g in groups if best[g] > 0] or [0.0])))
        for label in models
    }
    order = sorted(models, key=lambda label: score[label])
    choice = {"method": order[0], "runner_up": order[1] if len(order) > 1 else None}
    if choice["runner_up"]:
        a, b = order[0], order[1]
        # the geometric mean over the groups of the RMSE ratio, on the same bootstrap draws for both
        ratios = np.exp(np.mean([np.log(boot[a][g] / boot[b][g]) for g in groups], axis=0))
        point = float(np.exp(np.mean([np.log(rmse[a][g][0] / rmse[b][g][0]) for g in groups])))
        lo, hi = np.percentile(ratios, [2.5, 97.5])
        choice["ratio_to_runner_up"] = [point, float(lo), float(hi)]
    est = next(iter(models.values()))
    units = {}
    for g in groups:
        u = {est.state_units[i] for i in est.state_groups[g]}
        units[g] = u.pop() if len(u) == 1 else ""
    return {
        **choice,
        "rmse": rmse,
        "score": score,
        "units": units,
        "labelled": {g: int(len(first[g][0])) for g in groups},
        "blocks": int(len(blocks)),
        "block_s": block_s,
        "seconds": spans,
    }


def deploy_lines(choice: dict) -> list[str]:
    """What `fit` says of the choice: the model to deploy, its error with its interval, then every model's."""

    def errs(label):
        return ", ".join(
            f"{g} {r:.4g} {choice['units'][g]} [{lo:.4g}, {hi:.4g}]".replace("  ", " ")
            for g, (r, lo, hi) in choice["rmse"][label].items()
        )

    n_s = sum(b - a for spans in choice["seconds"].values() for a, b in spans)
    head = (
        f"deploy: {choice['method']}, the lowest error on {n_s:.1f} s of held-out labelled target seconds "
        f"({choice['blocks']} blocks; 95 % bootstrap intervals): {errs(choice['method'])}"
    )
    if choice.get("runner_up"):
        r, lo, hi = choice["ratio_to_runner_up"]
        verdict = "better than" if hi < 1 else "level with"
        head += f"; {r:.2f}x [{lo:.2f}, {hi:.2f}] the error of {choice['runner_up']}: {verdict} it on these seconds"
    return [head] + [f"  {label}: {errs(label)}" for label in choice["rmse"] if label != choice["method"]]


NO_TARGET_LABELS = (
    "deploy: no target label, so nothing here measures which model is better on the target. The source "
    "Test error says how well each model fits the labelled source; the domain-gap line how far apart the "
    "domains look to each model's states; neither ranks the models on the target. Give --target-labels S "
    "--set calibration_s=C to choose on held-out target seconds"
)
NO_HELD_OUT = (
    "deploy: the labelled target seconds all trained the models, so none is left to choose on: "
    "--set calibration_s=C holds the last C of them out (half choose the model, half set its intervals)"
)


def choose_for_run(trained: dict, dataset, say=print) -> dict | None:
    """The model to deploy among `trained` ({label: fitted Estimator} of one run), said line by line.

    None where there is one model, or nothing to choose on (no target label, or none held out): then
    `say` gets why, and what would let a run choose.
    """
    if len(trained) < 2:
        return None
    target_labels = next(iter(trained.values())).meta.get("target_labels") or {}
    if not target_labels:
        say(NO_TARGET_LABELS)
        return None
    if not target_labels.get("choice"):
        say(NO_HELD_OUT)
        return None
    choice = choose_deploy(trained, dataset, target_labels["choice"])
    for line in deploy_lines(choice):
        say(line)
    return choice
