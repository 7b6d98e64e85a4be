"""A few labelled seconds on the target (data/labelling.py): which samples keep their labels."""

import numpy as np
import pytest

from dsvb_pyro.data.labelling import segment_bounds, with_target_labels
from dsvb_pyro.data.scenarios import custom_scenario, get_scenario
from dsvb_pyro.data.schema import DataError, Recording, RobotDataset
from dsvb_pyro.training.loop import source_batches


def dataset(T=600, dt=0.1):
    rng = np.random.default_rng(0)
    recs = {}
    for cfg in ("a", "b", "c"):
        for split in ("Train", "Test"):
            recs[(cfg, split)] = Recording.fully_labelled(rng.normal(size=(T, 2)), rng.normal(size=(T, 3)), dt=dt)
    return RobotDataset(recs, ("y1", "y2"), ("x1", "x2", "x3"))


SC = custom_scenario(["a"], ["b", "c"])


def labelled_time(ds, cfg):
    rec = ds.get(cfg, "Train")
    return rec.time[rec.mask.any(axis=1)]


def test_first_keeps_the_first_seconds_of_each_target_train_split_only():
    ds = dataset()
    out = with_target_labels(ds, SC, 12.0, "first")
    for cfg in ("b", "c"):
        t = labelled_time(out, cfg)
        assert len(t) == 120 and t.max() < 12.0
        rec = out.get(cfg, "Train")
        assert np.isnan(rec.x[~rec.mask]).all() and (rec.mask.all(axis=1) | ~rec.mask.any(axis=1)).all()
        np.testing.assert_array_equal(rec.y, ds.get(cfg, "Train").y)
        assert out.get(cfg, "Test").mask.all()  # Test keeps its labels: it is the ground truth
    assert out.get("a", "Train").mask.all()  # the source is untouched
    assert out.meta["target_labels"]["segments"]["b"] == [(0.0, 11.9)]


def test_random_segments_are_seeded_disjoint_and_add_up_to_the_budget():
    ds = dataset()
    out = with_target_labels(ds, SC, 30.0, "random", segment_s=10.0, seed=3)
    again = with_target_labels(ds, SC, 30.0, "random", segment_s=10.0, seed=3)
    other = with_target_labels(ds, SC, 30.0, "random", segment_s=10.0, seed=4)
    for cfg in ("b", "c"):
        m = out.get(cfg, "Train").mask[:, 0]
        assert m.sum() == 300  # three whole 10-s segments of 100 samples
        starts = np.flatnonzero(m & ~np.r_[False, m[:-1]])
        assert np.all(starts % 100 == 0)
        np.testing.assert_array_equal(m, again.get(cfg, "Train").mask[:, 0])
    assert any(not np.array_equal(out.get(c, "Train").mask, other.get(c, "Train").mask) for c in ("b", "c"))


def test_uncertain_picks_the_segments_of_largest_score():
    ds = dataset()
    score = {cfg: np.full(600, 0.1) for cfg in ("b", "c")}
    score["b"][250:350] = 5.0  # segments 2 and 3 (samples 200-299, 300-399) share the peak ...
    score["b"][520:560] = 9.0  # ... segment 5 has a higher mean (40 samples at 9 -> 3.66 > 2.55)
    score["c"][0:100] = 2.0
    out = with_target_labels(ds, SC, 20.0, "uncertain", segment_s=10.0, scores=score)
    m = out.get("b", "Train").mask[:, 0]
    assert m.sum() == 200 and m[500:600].all() and (m[200:300].all() or m[300:400].all())
    assert out.get("c", "Train").mask[:100, 0].all()


def test_a_segment_with_unscored_samples_comes_last():
    ds = dataset()
    score = {cfg: np.linspace(1.0, 2.0, 600) for cfg in ("b", "c")}
    for cfg in ("b", "c"):
        score[cfg][:100] = np.nan  # segment 0 unscored
        score[cfg][100:190] = np.nan  # segment 1 scored in its last 10 samples alone ...
        score[cfg][190:200] = 50.0  # ... which are the largest: too few to count
    out = with_target_labels(ds, SC, 20.0, "uncertain", segment_s=10.0, scores=score)
    m = out.get("b", "Train").mask[:, 0]
    assert m[400:600].all() and m.sum() == 200
    feats = {cfg: np.ones((600, 2)) for cfg in ("b", "c")}
    every = with_target_labels(ds, SC, 60.0, "diverse", segment_s=10.0, scores=score, features=feats)
    assert every.get("b", "Train").mask.all()  # a budget of the whole recording takes the unscored segment too
    two = with_target_labels(ds, SC, 20.0, "diverse", segment_s=10.0, scores=score, features=feats)
    assert not two.get("b", "Train").mask[:200].any()


def _two_regimes(T=1000):
    """Ten 10-s segments per target Train split: six of regime A, then four of regime B, whose posterior
    std is larger; features say which regime a sample is in (a small per-segment score offset breaks ties)."""
    seg = np.arange(T) // 100
    features = np.stack([(seg >= 6).astype(float), np.zeros(T)], axis=1)
    score = np.where(seg >= 6, 2.0, 1.0) + 0.01 * seg
    return features, score


def test_diverse_spreads_the_labels_over_regimes_where_uncertain_takes_one():
    ds = dataset(T=1000)
    features, score = _two_regimes()
    scores, feats = {c: score for c in ("b", "c")}, {c: features for c in ("b", "c")}
    unc = with_target_labels(ds, SC, 20.0, "uncertain", scores=scores).get("b", "Train").mask[:, 0]
    div = with_target_labels(ds, SC, 20.0, "diverse", scores=scores, features=feats).get("b", "Train").mask[:, 0]
    assert unc[900:].all() and unc[800:900].all() and unc.sum() == 200  # the two most uncertain: both regime B
    assert div[900:].all() and div[500:600].all() and div.sum() == 200  # the most uncertain of B, then of A


def test_diverse_passes_over_an_uncertain_outlier_for_an_uncertain_typical_segment():
    ds = dataset(T=1000)
    seg = np.arange(1000) // 100
    features = np.stack([np.where(seg == 9, 10.0, 0.01 * seg), np.zeros(1000)], axis=1)  # segment 9 is unlike the rest
    score = np.where(seg == 9, 3.0, 1.0 + 0.1 * seg)  # ... and the most uncertain; segment 8 is next
    scores, feats = {c: score for c in ("b", "c")}, {c: features for c in ("b", "c")}
    unc = with_target_labels(ds, SC, 10.0, "uncertain", scores=scores).get("b", "Train").mask[:, 0]
    div = with_target_labels(ds, SC, 10.0, "diverse", scores=scores, features=feats).get("b", "Train").mask[:, 0]
    assert unc[900:].all() and unc.sum() == 100
    assert div[800:900].all() and div.sum() == 100


def test_diverse_needs_features_of_the_recording_s_length():
    ds = dataset()
    scores = {c: np.ones(600) for c in ("b", "c")}
    with pytest.raises(DataError, match="needs features"):
        with_target_labels(ds, SC, 10.0, "diverse", scores=scores)
    with pytest.raises(DataError, match=r"shape \(599, 2\); want \(600, F\)"):
        with_target_labels(ds, SC, 10.0, "diverse", scores=scores, features={c: np.ones((599, 2)) for c in ("b", "c")})


def test_segments_tile_the_recording():
    rec = dataset(T=95).get("b", "Train")
    bounds = segment_bounds(rec, 2.0)
    assert bounds[0] == (0, 20) and bounds[-1] == (80, 95) and all(b == c for (_, b), (c, _) in zip(bounds, bounds[1:]))


@pytest.mark.parametrize(
    "kw, needle",
    [
        ({"seconds": 0.0}, "positive number of seconds"),
        ({"seconds": float("nan")}, "positive number"),
        ({"select": "best"}, "first, random, uncertain, diverse"),
        ({"select": "uncertain"}, "uncertainty score"),
        ({"select": "diverse"}, "diverse label selection needs an uncertainty score"),
        ({"segment_s": -1.0}, "segment length"),
    ],
)
def test_bad_settings_are_refused(kw, needle):
    args = {"seconds": 10.0, "select": "first", **kw}
    with pytest.raises(DataError, match=needle):
        with_target_labels(dataset(), SC, **args)


# ------------------------------------------------------------------------------ in training (pipeline)
@pytest.fixture(scope="module")
def smoke_data():
    from dsvb_pyro.data.simulator import simulate_psf

    return simulate_psf(seed=0, train_len=400, test_len=120)


def _preset(**train):
    from dsvb_pyro.config import get_preset, with_overrides

    return with_overrides(get_preset("smoke"), train={"epochs": 2, **train})


def test_labelled_seconds_reach_the_training_windows_and_nothing_else(smoke_data):
    from dsvb_pyro.data.scaling import scale_recording
    from dsvb_pyro.training.pipeline import prepare
    from dsvb_pyro.training.trainers import training_windows

    prep0 = prepare(smoke_data, get_scenario(1), _preset())
    prep = prepare(smoke_data, get_scenario(1), _preset(target_label_s=6.0, label_select="first"))
    w, L = prep.windows, prep.preset.train.seq_len
    np.testing.assert_array_equal(w.y, prep0.windows.y)  # the measurements and the source are untouched
    src = w.domain == 1
    np.testing.assert_array_equal(w.mask[src], prep0.windows.mask[src])
    assert not prep0.windows.mask[~src].any()
    for cfg in prep.scenario.target:
        sub = w.of_configuration(cfg)
        rec = smoke_data.get(cfg, "Train")
        _, x_s, _ = scale_recording(rec, prep.scalers)
        for k, start in enumerate(sub.start):
            t = rec.time[start : start + L] - rec.time[0]
            assert (sub.mask[k].any(axis=1) == (t < 6.0)).all()  # labelled exactly where t < 6 s
            np.testing.assert_allclose(sub.x[k][sub.mask[k]], x_s[start : start + L][sub.mask[k]], rtol=1e-6)
    # the GRU trains on the source windows and the target windows that hold labelled seconds
    gru = training_windows(prep, "gru")
    assert gru.n_source == prep.windows.n_source and 0 < gru.n_target < prep.windows.n_target
    assert all(m.any() for m in gru.mask[gru.domain == 0])
    assert training_windows(prep0, "gru").n_target == 0
    assert prep.target_labels["segments"]["osc_rand_30"] == [(0.0, 5.9)]


def test_uncertain_labels_follow_the_posterior_std_after_half_the_epochs(smoke_data, monkeypatch, tmp_path):
    import dsvb_pyro.training.pipeline as pipeline
    from dsvb_pyro.estimator import Estimator

    prep = pipeline.prepare(
        smoke_data,
        get_scenario(1),
        _preset(epochs=2, target_label_s=5.0, label_select="uncertain", label_segment_s=5.0),
    )
    assert prep.target_labels is None and not prep.windows.mask[prep.windows.domain == 0].any()
    seen, feats, real = {}, {}, pipeline.posterior_scores

    def scores(model, p):  # the real scores, recorded, with a constructed peak in the 3rd segment of one target
        out, features = real(model, p)
        seen.update(out)
        feats.update(features)
        out = {k: v.copy() for k, v in out.items()}
        out["osc_rand_30"][100:150] += 10.0
        return out, features

    monkeypatch.setattr(pipeline, "posterior_scores", scores)
    with pytest.raises(DataError, match="train dsvb before gru"):
        Estimator("gru").fit(prep, progress=False)
    model = Estimator("dsvb-gru").fit(prep, progress=False, run=tmp_path)
    assert model.meta["epochs_completed"] == 2 and (tmp_path / "checkpoint_zero_shot.pt").exists()
    # a minimum of batches stretches both halves alike, and the epochs completed count both
    fresh = pipeline.prepare(smoke_data, get_scenario(1), prep.preset)
    per_epoch = source_batches(prep.preset.train, fresh.windows.n_source)
    stretched = Estimator("dsvb-gru", train={"min_source_batches": 4 * per_epoch}).fit(fresh, progress=False)
    assert stretched.meta["epochs_completed"] == 4 and len(stretched.fit_state.history) == 2
    assert prep.target_labels["segments"]["osc_rand_30"] == [(10.0, 14.9)]
    want = int(np.argmax([seen["rand_rand_60"][a : a + 50].mean() if a else -np.inf for a in range(0, 400, 50)]))
    assert prep.target_labels["segments"]["rand_rand_60"] == [(5.0 * want, 5.0 * want + 4.9)]
    assert set(seen) == set(prep.scenario.target)
    warm = prep.preset.train.seq_len - prep.preset.train.eval_stride  # samples of the first window with less memory
    assert all(np.isnan(v[:warm]).all() and np.all(v[warm:] > 0) for v in seen.values())
    rec = smoke_data.get(
        "rand_rand_60", "Train"
    )  # the diverse selection's features: posterior mean state, scaled measurements
    assert feats["rand_rand_60"].shape == (rec.length, smoke_data.n_x + smoke_data.n_y)
    np.testing.assert_allclose(feats["rand_rand_60"][:, smoke_data.n_x :], prep.scalers.y.transform(rec.y), rtol=1e-6)
    gru = Estimator("gru").fit(prep, progress=False)  # now with the same labels
    assert gru.meta["target_labels"] == model.meta["target_labels"]


def test_gru_ft_pretrains_on_the_source_alone_then_fine_tunes_on_the_labelled_target(smoke_data, tmp_path):
    """gru-ft = the GRU of the same seed trained on the source windows only, then `finetune_epochs`
    on the target windows that hold labels, at `finetune_lr`; it needs labelled target seconds."""
    import torch

    from dsvb_pyro.estimator import Estimator
    from dsvb_pyro.training.loop import load_checkpoint
    from dsvb_pyro.training.pipeline import prepare

    with pytest.raises(DataError, match="gru-ft fine-tunes on labelled target seconds"):
        Estimator("gru-ft").fit(prepare(smoke_data, get_scenario(1), _preset()), progress=False)
    prep = prepare(smoke_data, get_scenario(1), _preset(target_label_s=6.0, finetune_epochs=3, finetune_lr=5e-3))
    ft = Estimator("gru-ft", seed=2).fit(prep, run=tmp_path, progress=False)
    assert ft.meta["epochs_completed"] == 2 + 3 and len(ft.fit_state.history) == 3
    pre = load_checkpoint(tmp_path / "checkpoint_pretrain.pt")
    source_only = Estimator("gru", seed=2).fit(prepare(smoke_data, get_scenario(1), _preset()), progress=False)
    assert all(torch.equal(v, pre["modules"]["net"][k]) for k, v in source_only.net.state_dict().items())
    assert load_checkpoint(tmp_path / "checkpoint.pt")["optimizers"]["opt"]["param_groups"][0]["lr"] == 5e-3
    # it learned from the target labels: its error there is below the source-only GRU's
    w = prep.windows
    tgt = w.subset(np.flatnonzero((w.domain == 0) & w.mask.any(axis=(1, 2))))
    y, x, m = (torch.as_tensor(a) for a in (tgt.y, tgt.x, tgt.mask))

    def mse(est):
        return float((((est.predict_scaled(y) - x) ** 2) * m).sum() / m.sum())

    assert mse(ft) < mse(source_only)


def test_labelled_share_brings_the_labelled_target_windows_into_every_batch(smoke_data, monkeypatch, capsys):
    """With `labelled_share`, each training batch of DSVB and of the GRU holds that share of target windows with
    labels (far more than their share of the pool); gru-ft's target-only second stage trains as before; the
    fit command refuses the option without labelled target seconds."""
    from dsvb_pyro import fit as fit_cli
    from dsvb_pyro.estimator import Estimator
    from dsvb_pyro.training import dsvb_plan, regressor_plan  # noqa: F401
    from dsvb_pyro.training.pipeline import prepare

    prep = prepare(smoke_data, get_scenario(1), _preset(target_label_s=6.0, labelled_share=0.25))
    w = prep.windows
    assert (w.mask.any(axis=(1, 2)) & (w.domain == 0)).mean() < 0.1
    shares = []

    def spy(original):
        def wrapped(self, batch):
            has = batch["mask"].flatten(1).any(dim=1) & (batch["domain"] == 0)
            shares.append((int(has.sum()), len(has)))
            return original(self, batch)

        return wrapped

    monkeypatch.setattr(dsvb_plan.DSVBPlan, "train_step", spy(dsvb_plan.DSVBPlan.train_step))
    monkeypatch.setattr(regressor_plan.RegressorPlan, "train_step", spy(regressor_plan.RegressorPlan.train_step))
    full = prep.preset.train.batch_size
    for label in ("dsvb-gru", "gru"):
        shares.clear()
        Estimator(label).fit(prep, progress=False)
        full_batches = [n for n, size in shares if size == full]  # an epoch's last batch may be short
        assert len(full_batches) >= 2 and min(full_batches) >= round(0.25 * full)
    shares.clear()
    Estimator("gru-ft").fit(prep, progress=False)
    assert shares[-1][0] == shares[-1][1]  # the second stage: labelled target windows only
    capsys.readouterr()
    assert fit_cli.main(["--data", str(smoke_data.meta.get("path", "unused")), "--set", "labelled_share=0.25"]) == 3
    assert "--set labelled_share needs --target-labels" in capsys.readouterr().err


def test_dsvb_ft_trains_as_dsvb_then_adapts_on_every_target_window(smoke_data, tmp_path, monkeypatch):
    """dsvb+-gru-ft = dsvb+-gru of the same seed, then `adapt_epochs` on the target windows alone (labelled
    and unlabelled), at `adapt_lr`, without the adversarial term or a discriminator step; it lowers the
    negative ELBO on the target windows, and it runs zero-shot too (then on the ELBO alone)."""
    import torch
    from pyro.infer import TraceMeanField_ELBO

    from dsvb_pyro.estimator import Estimator
    from dsvb_pyro.training import dsvb_plan, regressor_plan  # noqa: F401
    from dsvb_pyro.training.loop import load_checkpoint, seed_everything
    from dsvb_pyro.training.pipeline import prepare

    prep = prepare(smoke_data, get_scenario(1), _preset(target_label_s=6.0, adapt_epochs=4, adapt_lr=5e-3))
    w = prep.windows
    target = w.subset(np.flatnonzero(w.domain == 0))
    seen = []

    def spy(original):
        def wrapped(self, batch):
            seen.append((bool(self.adversarial), batch["domain"].sum().item(), len(batch["domain"])))
            return original(self, batch)

        return wrapped

    monkeypatch.setattr(dsvb_plan.DSVBPlan, "train_step", spy(dsvb_plan.DSVBPlan.train_step))
    ft = Estimator("dsvb+-gru-ft", seed=1).fit(prep, run=tmp_path / "ft", progress=False)
    monkeypatch.undo()
    assert ft.label == "dsvb+-gru-ft" and ft.has_posterior and ft.meta["epochs_completed"] == 2 + 4
    adapting = [s for s in seen if not s[0]]
    assert adapting and all(src == 0 for _, src, _ in adapting)  # target windows only
    assert sum(n for _, _, n in adapting) == 4 * len(target)  # every target window once per epoch
    plain = Estimator("dsvb+-gru", seed=1).fit(prep, run=tmp_path / "plain", progress=False)
    pre = load_checkpoint(tmp_path / "ft" / "checkpoint_pretrain.pt")
    assert all(torch.equal(v, pre["modules"]["net"][k]) for k, v in plain.net.state_dict().items())
    # no discriminator step while adapting: its weights are the pretrained ones
    disc = {k: v for k, v in ft.net.state_dict().items() if k.startswith("discriminator.")}
    assert all(torch.equal(v, pre["modules"]["net"][k]) for k, v in disc.items())
    last = load_checkpoint(tmp_path / "ft" / "checkpoint.pt")
    assert last["optimizers"]["opt"]["param_groups"][0]["lr"] == 5e-3
    assert "bce" not in ft.fit_state.history[-1] and "bce" in plain.fit_state.history[-1]

    def target_loss(est):
        seed_everything(0)
        b = {k: torch.as_tensor(v) for k, v in (("y", target.y), ("x", target.x), ("mask", target.mask))}
        with torch.no_grad():
            return float(
                TraceMeanField_ELBO().differentiable_loss(est.net.model, est.net.guide, b["y"], b["x"], b["mask"], None)
            )

    assert target_loss(ft) < target_loss(plain)
    zero = Estimator("dsvb+-gru-ft", seed=1).fit(
        prepare(smoke_data, get_scenario(1), _preset(adapt_epochs=1)), progress=False
    )
    assert zero.meta["epochs_completed"] == 3 and "target_labels" not in zero.meta


@pytest.mark.parametrize("select", ["first", "uncertain", "diverse"])
def test_labels_after_pretraining_enter_in_the_adaptation_alone(smoke_data, tmp_path, monkeypatch, select):
    """pretrain_labels=False: dsvb+-gru-ft's first stage is the zero-shot dsvb+-gru of the same seed, weight
    for weight; the labelled seconds (for `uncertain`, chosen by that finished model's posterior std) reach
    the adaptation only."""
    import torch

    import dsvb_pyro.training.pipeline as pipeline
    from dsvb_pyro.estimator import Estimator
    from dsvb_pyro.training import dsvb_plan, regressor_plan  # noqa: F401
    from dsvb_pyro.training.loop import load_checkpoint
    from dsvb_pyro.training.pipeline import prepare

    over = dict(target_label_s=5.0, label_select=select, label_segment_s=5.0, adapt_epochs=2)
    prep = prepare(smoke_data, get_scenario(1), _preset(pretrain_labels=False, **over))
    zero_shot = Estimator("dsvb+-gru", seed=3).fit(prepare(smoke_data, get_scenario(1), _preset()), progress=False)
    scored, real = [], pipeline.posterior_scores

    def scores(model, p):  # which weights chose the labels
        scored.append({k: v.clone() for k, v in model.net.state_dict().items()})
        return real(model, p)

    labelled_batches = []

    def spy(original):
        def wrapped(self, batch):
            labelled_batches.append((bool(self.adversarial), bool(batch["mask"][batch["domain"] == 0].any())))
            return original(self, batch)

        return wrapped

    monkeypatch.setattr(pipeline, "posterior_scores", scores)
    monkeypatch.setattr(dsvb_plan.DSVBPlan, "train_step", spy(dsvb_plan.DSVBPlan.train_step))
    ft = Estimator("dsvb+-gru-ft", seed=3).fit(prep, run=tmp_path, progress=False)
    monkeypatch.undo()
    pre = load_checkpoint(tmp_path / "checkpoint_pretrain.pt")["modules"]["net"]
    assert all(torch.equal(v, pre[k]) for k, v in zero_shot.net.state_dict().items())
    assert ft.meta["epochs_completed"] == 2 + 2 and not (tmp_path / "checkpoint_zero_shot.pt").exists()
    first_stage = [labelled for adversarial, labelled in labelled_batches if adversarial]
    adapting = [labelled for adversarial, labelled in labelled_batches if not adversarial]
    assert first_stage and not any(first_stage) and any(adapting)
    assert ft.meta["target_labels"]["select"] == select and prep.target_labels == ft.meta["target_labels"]
    if select != "first":
        assert len(scored) == 1 and all(torch.equal(v, scored[0][k]) for k, v in zero_shot.net.state_dict().items())
    else:
        assert not scored and ft.meta["target_labels"]["segments"]["osc_rand_30"] == [(0.0, 4.9)]
