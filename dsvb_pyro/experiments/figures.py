"""The grid's figures: Fig. 3 (force and tip distance on the target), Fig. 4 (t-SNE) and the training curves.

They are drawn from the runs the CSV lists and the models and histories those runs left in
their folders (:func:`store.run_dir`), so they can be redrawn without retraining.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from .. import plots
from ..data.io import load_dataset
from ..data.scenarios import get_scenario
from ..data.schema import DataError
from ..estimator import Estimator
from ..evaluation.point import predict_series
from .presets import figure_tag
from .store import read_runs, run_dir, runs_of

#: The two methods Fig. 3 and Fig. 4 compare, run with the same seed.
COMPARED = ("gru", "dsvb-gru")


def _shared_seed(runs: dict, out: Path, preset: str, scenario: int, methods=COMPARED) -> int | None:
    """The lowest seed the CSV lists for every method in `methods` whose saved models are all on disk."""
    seeds = set.intersection(*(set(runs.get(m, ())) for m in methods))
    for seed in sorted(seeds):
        if all((run_dir(out, preset, scenario, m, seed) / "model.pt").is_file() for m in methods):
            return seed
    return None


def _series(model, rec):
    """Scaled and physical state predictions of a loaded model on a recording."""
    t = model.preset.train
    pred_s = predict_series(model.predict_scaled, model.scalers.y.transform(rec.y), t.seq_len, t.eval_stride)
    return pred_s, model.scalers.x.inverse_transform(pred_s)


def _histories(df, out: Path, preset: str, scenarios) -> dict:
    """{(scenario, method, seed): history} of the CSV's runs whose folder holds a history.json."""
    histories = {}
    for sc in scenarios:
        for method, seeds in runs_of(df, preset, sc).items():
            for seed in seeds:
                path = run_dir(out, preset, sc, method, seed) / "history.json"
                if not path.is_file():
                    continue
                try:
                    histories[(int(sc), method, seed)] = json.loads(path.read_text())
                except (OSError, UnicodeDecodeError, ValueError) as exc:
                    raise DataError(
                        f"{path}: not readable JSON ({type(exc).__name__}: {exc}); delete it, or rerun that run"
                    ) from None
    return histories


def make_figures(
    csv_path: Path,
    out: Path,
    figures: Path,
    preset: str,
    scenarios,
    data: Path,
    tsne_points: int = 1500,
    seconds: float = 120.0,
    say=print,
    trust_pickle: bool | None = None,
) -> list[Path]:
    """Fig. 3 (force and tip distance on target test), Fig. 4 (t-SNE), training curves; returns the files written.

    The runs drawn are those `csv_path` lists for `preset`, read from their folders under `out`."""
    # matplotlib is imported only to draw (as in plots.py), and with a backend that needs no display.
    import matplotlib

    matplotlib.use("Agg")
    torch.set_num_threads(1)  # small ops: one thread is faster than two on a shared 2-core machine

    figures = Path(figures)
    figures.mkdir(parents=True, exist_ok=True)
    written = []
    df = read_runs(csv_path)
    dataset = load_dataset(data, trust_pickle=trust_pickle)
    names = list(dataset.state_names)
    fig3_rows, tsne_rows = [], []
    for sc in scenarios:
        scenario = get_scenario(sc)
        seed = _shared_seed(runs_of(df, preset, sc), out, preset, sc)
        if seed is None:
            continue
        models = {m: Estimator.load(run_dir(out, preset, sc, m, seed)) for m in COMPARED}
        cfg = scenario.target[0]
        rec = dataset.get(cfg, "Test")
        preds = {}
        for label, m in (("GRU", models["gru"]), ("DSVB-GRU", models["dsvb-gru"])):
            preds[label] = _series(m, rec)[1]
        n = min(len(p) for p in preds.values())
        fig3_rows.append(
            {
                "title": f"S{sc} {scenario.name}: {cfg} (target, Test), seed {seed}",
                "time": rec.time[:n],
                "truth": rec.x[:n],
                "predictions": {k: v[:n] for k, v in preds.items()},
            }
        )
        # t-SNE: scaled truth and DSVB posterior means on the Test split of both domains.
        rng = np.random.default_rng(seed)
        x_scaler = models["dsvb-gru"].scalers.x
        truth, latent, dom = [], [], []
        for domain, cfgs in (("source", scenario.source), ("target", scenario.target)):
            tr, la = [], []
            for c in cfgs:
                r = dataset.get(c, "Test")
                pred_s = _series(models["dsvb-gru"], r)[0]
                k = len(pred_s)
                ok = r.mask[:k].all(axis=1)
                tr.append(x_scaler.transform(np.where(r.mask[:k], r.x[:k], 0.0))[ok])
                la.append(pred_s[ok])
            tr, la = np.concatenate(tr), np.concatenate(la)
            pick = rng.choice(len(tr), size=min(tsne_points, len(tr)), replace=False)
            truth.append(tr[pick])
            latent.append(la[pick])
            dom += [domain] * len(pick)
        tsne_rows.append(
            {
                "title": f"S{sc} {scenario.name}, seed {seed}",
                "truth": np.concatenate(truth),
                "latent": np.concatenate(latent),
                "domain": np.array(dom),
            }
        )
    if fig3_rows:
        fig = plots.plot_force_tip_series(fig3_rows, names, seconds=seconds)
        written.append(_save(fig, figures / f"fig3_force_tip_{figure_tag(preset)}.png"))
    else:
        say(
            f"figures: no gru and dsvb-gru runs of the same seed in {csv_path} with saved models under "
            f"{Path(out) / preset}; Fig. 3 and t-SNE skipped"
        )
    if tsne_rows:
        fig = plots.plot_tsne_domains(tsne_rows, seed=0)
        written.append(_save(fig, figures / f"fig4_tsne_{figure_tag(preset)}.png"))
    histories = _histories(df, out, preset, scenarios)
    if histories:
        fig = plots.plot_training_curves(histories)
        written.append(_save(fig, figures / f"training_curves_{figure_tag(preset)}.png"))
    for p in written:
        say(f"figure: {p}")
    return written


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path
