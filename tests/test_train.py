"""Training: determinism, checkpoints and resume, early stopping, finite gradients, baselines."""

import numpy as np
import pytest
import torch

from dsvb_pyro.config import get_preset, with_overrides
from dsvb_pyro.data.scenarios import get_scenario
from dsvb_pyro.data.simulator import ensure_simulated
from dsvb_pyro.estimator import Estimator
from dsvb_pyro.training.checkpoints import load_checkpoint
from dsvb_pyro.training.dsvb_plan import DSVBPlan
from dsvb_pyro.training.pipeline import prepare
from dsvb_pyro.training.regressor_plan import RegressorPlan
from dsvb_pyro.training.trainers import training_windows


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    ds = ensure_simulated(tmp_path_factory.mktemp("psf"), seed=0, train_len=600, test_len=200, progress=False)
    return prepare(ds, get_scenario(1), get_preset("smoke"))


def _params(model):
    return {k: v.clone() for k, v in model.net.state_dict().items()}


def _interrupted(monkeypatch, cls, after_steps: int, run) -> None:
    """Call `run()` with `cls.train_step` raising KeyboardInterrupt after `after_steps` steps (a run killed
    mid-training), then give `cls` its train_step back."""
    step, calls = cls.train_step, []

    def killed(self, batch):
        calls.append(1)
        if len(calls) > after_steps:
            raise KeyboardInterrupt("simulated interruption")
        return step(self, batch)

    monkeypatch.setattr(cls, "train_step", killed)
    with pytest.raises(KeyboardInterrupt):
        run()
    monkeypatch.setattr(cls, "train_step", step)


def test_same_seed_same_result_and_other_seed_differs(smoke):
    a = _params(Estimator("dsvb-gru", seed=3).fit(smoke, progress=False))
    b = _params(Estimator("dsvb-gru", seed=3).fit(smoke, progress=False))
    c = _params(Estimator("dsvb-gru", seed=4).fit(smoke, progress=False))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert any(not torch.equal(a[k], c[k]) for k in a)


@pytest.mark.parametrize("method", ["dsvb-gru", "gru"])
def test_killed_mid_epoch_and_resumed_equals_uninterrupted(smoke, tmp_path, method, monkeypatch):
    full = Estimator(method, seed=1).fit(smoke, run=tmp_path / "full", progress=False)
    n_batches = full.fit_state.history[0]["steps"]
    cls = DSVBPlan if method.startswith("dsvb") else RegressorPlan
    # killed in the second epoch, after the first epoch's checkpoint was written
    _interrupted(
        monkeypatch,
        cls,
        n_batches,
        lambda: Estimator(method, seed=1).fit(smoke, run=tmp_path / "cut", progress=False),
    )
    ck = load_checkpoint(tmp_path / "cut" / "checkpoint.pt")
    assert ck["state"]["epoch"] == 1
    resumed = Estimator(method, seed=1).fit(smoke, run=tmp_path / "cut", resume=True, progress=False)
    a, b = _params(full), _params(resumed)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert [h["loss"] for h in full.fit_state.history] == [h["loss"] for h in resumed.fit_state.history]


def test_resume_on_other_data_is_refused(smoke, tmp_path):
    """A checkpoint remembers which simulated data it was trained on: other data (here another seed) cannot continue
    it."""
    from dsvb_pyro.config import ConfigError

    run = tmp_path / "run"
    Estimator("gru", seed=0).fit(smoke, run=run, progress=False)
    assert (
        load_checkpoint(run / "checkpoint.pt")["data"]["simulator_version"] == smoke.dataset.meta["simulator_version"]
    )
    Estimator("gru", seed=0).fit(smoke, run=run, resume=True, progress=False)  # same data: resumes
    other = ensure_simulated(tmp_path / "other", seed=1, train_len=600, test_len=200, progress=False)
    prep = prepare(other, smoke.scenario, smoke.preset)
    # the run folder's fingerprint refuses other data first (tests/test_cli.py); without it, the checkpoint does
    (run / "fingerprint.json").unlink()
    with pytest.raises(ConfigError, match=r"trained on other data \(seed 1, trained on 0\)"):
        Estimator("gru", seed=0).fit(prep, run=run, resume=True, progress=False)


def test_checkpoint_is_written_atomically_and_loads_weights_only(smoke, tmp_path):
    Estimator("dsvb-gru", seed=0).fit(smoke, run=tmp_path, progress=False)
    assert (tmp_path / "checkpoint.pt").exists()
    assert not list(tmp_path.glob("*.tmp"))
    ck = load_checkpoint(tmp_path / "checkpoint.pt")  # torch.load(weights_only=True) inside
    assert ck["state"]["epoch"] == smoke.preset.train.epochs


def test_finite_losses_and_gradients_over_a_smoke_run(smoke):
    m = Estimator("dsvb-gru", seed=0).fit(smoke, progress=False)
    for record in m.fit_state.history:
        assert all(np.isfinite(v) for v in record.values())
    for p in m.net.vrnn.parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all()
    for p in m.net.discriminator.parameters():
        assert torch.isfinite(p).all()


@pytest.mark.filterwarnings("ignore:Encountered NaN")
def test_a_non_finite_measurement_stops_training_naming_the_term(smoke):
    """Training runs without Pyro's per-site distribution checks (DSVBPlan.validate_distributions): a NaN
    that got past the data checks still stops the run, at its first step, with the term and epoch named."""
    import dataclasses

    from dsvb_pyro.training import loop as train

    windows = training_windows(smoke, "dsvb")
    y = windows.y.copy()
    y[:, 3, 0] = np.nan  # in every window, so the first batch has it
    bad = dataclasses.replace(windows, y=y)
    method = DSVBPlan(bad.y.shape[-1], bad.x.shape[-1], smoke.preset.model, smoke.preset.train)
    assert method.validate_distributions is False
    calls = []
    step = method.train_step
    method.train_step = lambda b: calls.append(1) or step(b)
    with pytest.raises(
        FloatingPointError, match=r"dsvb: non-finite \w+ at epoch 1; DSVBPlan.validate_distributions = True"
    ):
        train.fit(method, bad, smoke.preset.train, progress=False)
    assert len(calls) == 1


def test_early_stopping_uses_source_validation_only(smoke, tmp_path):
    preset = with_overrides(smoke.preset, train={"val_share": 0.2, "patience": 1, "epochs": 6, "stride": 5})
    prep = prepare(smoke.dataset, smoke.scenario, preset)
    assert prep.val_windows is not None and (prep.val_windows.domain == 1).all()
    m = Estimator("gru", seed=0).fit(prep, progress=False)
    vals = [h["val_rmse"] for h in m.fit_state.history]
    assert m.fit_state.best_epoch == int(np.argmin(vals)) + 1
    assert len(vals) <= 6


def test_patience_without_source_validation_is_refused(smoke):
    """Early stopping has nothing to watch without a validation split: refused at every entry point."""
    from dsvb_pyro.config import ConfigError

    with pytest.raises(ConfigError, match="val_share"):
        with_overrides(smoke.preset, train={"patience": 2})


def test_baseline_and_oracle_windows(smoke):
    src = training_windows(smoke, "gru")
    assert (src.domain == 1).all() and src.mask.any()
    oracle = training_windows(smoke, "oracle")
    assert len(oracle) == len(smoke.windows)
    assert oracle.mask.all()  # the oracle sees target labels (simulated data are fully labelled)
    dsvb = training_windows(smoke, "dsvb")
    assert not dsvb.mask[dsvb.domain == 0].any()  # DSVB never sees a target label


def test_save_load_round_trip_predicts_the_same(smoke, tmp_path):
    m = Estimator("dsvb-gru", seed=0).fit(smoke, progress=False)
    m.save(tmp_path)
    loaded = Estimator.load(tmp_path)
    y = torch.as_tensor(smoke.windows.y[:4])
    assert torch.equal(m.predict_scaled(y), loaded.predict_scaled(y))
    assert loaded.state_names == smoke.dataset.state_names
    assert loaded.measurement_units == smoke.dataset.measurement_units and loaded.label == m.label == "dsvb-gru"
    before = m.evaluate()
    assert before["target"]["rmse"] > 0 and np.isfinite(before["source"]["rmse"])
    assert set(before["source"]) >= {"rmse", "rmse_force", "rmse_markers", "rmse_force_phys", "rmse_markers_phys"}


def test_lstm_variants_train(smoke):
    """DSVB with an LSTM memory and the LSTM baseline: LSTM cells inside, the loss falls, and the states
    are predicted better than by their training mean (0 in standardised units)."""
    from dsvb_pyro.config import with_overrides

    prep = prepare(smoke.dataset, smoke.scenario, with_overrides(smoke.preset, train={"epochs": 8, "stride": 2}))
    for method, module in (("dsvb-lstm", lambda m: m.net.vrnn.memory.rnn), ("lstm", lambda m: m.net.rnn)):
        m = Estimator(method, seed=0).fit(prep, progress=False)
        assert isinstance(module(m.plan), torch.nn.LSTM)
        losses = [h["loss"] for h in m.fit_state.history]
        assert len(losses) == 8 and losses[-1] < losses[0]
        src = m.evaluate()["source"]["rmse"]
        m.plan = _Constant(smoke.dataset.n_x)
        constant = m.evaluate()["source"]["rmse"]
        assert src < 0.7 * constant, (method, src, constant)


def test_early_stopping_stops_after_patience_epochs_and_keeps_the_best_weights(smoke):
    """A method whose source validation error is best at epoch 2 and worse after: with patience 2,
    training stops at epoch 4 and ends with the weights of epoch 2."""
    from dsvb_pyro.config import TrainConfig
    from dsvb_pyro.training.loop import fit

    class Drifting:
        name = "gru"

        def __init__(self):
            self.w = torch.nn.Linear(1, 1)
            torch.nn.init.zeros_(self.w.weight)
            torch.nn.init.zeros_(self.w.bias)
            self.modules, self.optimizers = {"net": self.w}, {}

        def train_step(self, b):
            with torch.no_grad():
                self.w.bias += 1.0  # one step per epoch: the batch holds every window
            return {"loss": 0.0}

        def predict(self, y):
            offset = self.w.bias - 2.0  # exact at the end of epoch 2
            return torch.zeros(*y.shape[:2], smoke.dataset.n_x) + offset.abs() + torch.as_tensor(val.x[: len(y)])

    val = smoke.windows.subset(np.flatnonzero(smoke.windows.domain == 1)[:8])
    train = smoke.windows.subset(np.flatnonzero(smoke.windows.domain == 1))
    cfg = TrainConfig(epochs=20, batch_size=len(train), val_share=0.1, patience=2)
    m = Drifting()
    state = fit(m, train, cfg, val_windows=val, progress=False)
    assert state.epoch == 4 and state.best_epoch == 2
    assert [round(h["val_rmse"], 6) for h in state.history] == [1.0, 0.0, 1.0, 2.0]
    assert float(m.w.bias.detach()) == pytest.approx(2.0)  # the best epoch's weights are restored


def test_the_loop_numbers_steps_across_epochs_and_averages_a_term_over_the_steps_that_report_it(smoke):
    """`step` counts the stage's optimiser steps across epochs (DSVB's adv_every picks its adversarial steps
    by it), and a term that only some steps report is averaged over those steps, not over all."""
    from dsvb_pyro.config import TrainConfig
    from dsvb_pyro.training.loop import fit

    class EvenSteps:
        name = "gru"

        def __init__(self):
            self.w = torch.nn.Linear(1, 1)
            self.modules, self.optimizers, self.seen = {"net": self.w}, {}, []

        def train_step(self, b):
            self.seen.append(self.step)
            return {"loss": 1.0, **({"bce": float(self.step)} if self.step % 2 == 0 else {})}

    train = smoke.windows.subset(np.flatnonzero(smoke.windows.domain == 1)[:9])
    m = EvenSteps()
    state = fit(m, train, TrainConfig(epochs=2, batch_size=3), progress=False)
    assert m.seen == [0, 1, 2, 3, 4, 5]
    assert [h["bce"] for h in state.history] == [1.0, 4.0]  # mean of steps 0, 2; step 4 alone
    assert [h["loss"] for h in state.history] == [1.0, 1.0]


class _Constant:
    """A predictor of the standardised training mean, 0, for every state."""

    def __init__(self, n_x):
        self.n_x = n_x

    def predict(self, y):
        return torch.zeros(*y.shape[:2], self.n_x)


def test_estimator_predicts_in_physical_units_and_samples_only_a_posterior(smoke):
    """predict(y) of a recording = the scaled test-time rule stitched as in evaluation, mapped back to
    physical units, with the posterior std (DSVB) or None (a point estimate); sample_posterior draws
    paths around it (DSVB) and is refused for a baseline."""
    from dsvb_pyro.data.schema import DataError
    from dsvb_pyro.evaluation.point import predict_series

    dsvb = Estimator("dsvb-gru", seed=0).fit(smoke, progress=False)
    gru = Estimator("gru", seed=0).fit(smoke, progress=False)
    rec = smoke.dataset.get(smoke.scenario.target[0], "Test")
    t, (ys, xs) = smoke.preset.train, smoke.scalers
    for est in (dsvb, gru):
        want = xs.inverse_transform(predict_series(est.predict_scaled, ys.transform(rec.y), t.seq_len, t.eval_stride))
        np.testing.assert_allclose(est.predict(rec.y).loc, want, rtol=1e-5, atol=1e-6)
    pred = dsvb.predict(rec.y)
    assert pred.scale.shape == pred.loc.shape and (pred.scale > 0).all() and gru.predict(rec.y).scale is None
    draws = dsvb.sample_posterior(rec.y, 50, seed=0)
    assert draws.shape == (50, *pred.loc.shape)
    inside = np.abs(draws.mean(0) - pred.loc) < 3 * pred.scale  # the draws' mean stays near the mean path
    assert inside.mean() > 0.9
    with pytest.raises(DataError, match="point estimate, no posterior"):
        gru.sample_posterior(rec.y, 5)
    with pytest.raises(DataError, match=r"expected \[T, 2\]"):
        dsvb.predict(rec.y[:, :1])


def test_lr_factor_constant_and_cosine():
    from dsvb_pyro.config import ConfigError
    from dsvb_pyro.training.loop import lr_factor

    assert [lr_factor("constant", e, 5) for e in range(5)] == [1.0] * 5
    cos = [lr_factor("cosine", e, 4) for e in range(4)]
    assert cos[0] == 1.0 and cos[2] == pytest.approx(0.5) and cos[1] == pytest.approx((1 + 2**-0.5) / 2)
    assert all(a > b > 0 for a, b in zip(cos, cos[1:]))
    with pytest.raises(ConfigError, match="lr_schedule"):
        lr_factor("step", 0, 4)
    with pytest.raises(ConfigError, match="lr_schedule must be one of constant, cosine, got 'linear'"):
        with_overrides(get_preset("smoke"), train={"lr_schedule": "linear"})


def _step_sizes_seen(cls, monkeypatch):
    """Record, at every training step of `cls`, the step size of each of its optimisers."""
    seen, step = [], cls.train_step

    def recording(self, batch):
        seen.append({k: opt.param_groups[0]["lr"] for k, opt in self.optimizers.items()})
        return step(self, batch)

    monkeypatch.setattr(cls, "train_step", recording)
    return seen


@pytest.mark.parametrize("schedule", ["constant", "cosine"])
def test_lr_schedule_sets_every_optimisers_step_size_per_epoch(smoke, schedule, monkeypatch):
    from dsvb_pyro.training.loop import lr_factor

    seen = _step_sizes_seen(DSVBPlan, monkeypatch)
    est = Estimator("dsvb-gru", seed=0, train={"epochs": 3, "lr_schedule": schedule, "lr": 2e-3, "disc_lr": 1e-3})
    est.fit(smoke, progress=False)
    steps = [h["steps"] for h in est.fit_state.history]
    expected = [
        {"opt": 2e-3 * lr_factor(schedule, e, 3), "disc_opt": 1e-3 * lr_factor(schedule, e, 3)}
        for e, n in enumerate(steps)
        for _ in range(n)
    ]
    assert len(seen) == len(expected) and seen[0].keys() == expected[0].keys()
    for got, want in zip(seen, expected):
        assert got == pytest.approx(want, rel=1e-12)
    assert (len({s["opt"] for s in seen}) == 1) == (schedule == "constant")


def test_lr_schedule_resumed_mid_run_equals_uninterrupted(smoke, tmp_path, monkeypatch):
    train = {"epochs": 3, "lr_schedule": "cosine"}
    full = Estimator("dsvb-gru", seed=1, train=train).fit(smoke, run=tmp_path / "full", progress=False)
    n_batches = full.fit_state.history[0]["steps"]
    _interrupted(
        monkeypatch,
        DSVBPlan,
        2 * n_batches,  # killed in the third epoch
        lambda: Estimator("dsvb-gru", seed=1, train=train).fit(smoke, run=tmp_path / "cut", progress=False),
    )
    resumed = Estimator("dsvb-gru", seed=1, train=train).fit(smoke, run=tmp_path / "cut", resume=True, progress=False)
    a, b = _params(full), _params(resumed)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_lr_schedule_restarts_at_the_second_stages_step_size(smoke, monkeypatch):
    """gru-ft's fine-tuning is a stage of its own: its schedule starts at finetune_lr, not where the first ended."""
    from dsvb_pyro.training.loop import fit as train_fit
    from dsvb_pyro.training.loop import lr_factor
    from dsvb_pyro.training.stages import second_stage
    from dsvb_pyro.training.trainers import make_plan

    t = with_overrides(get_preset("smoke"), train={"epochs": 2, "lr_schedule": "cosine"}).train
    model = get_preset("smoke").model
    m = make_plan("gru", smoke.dataset.n_y, smoke.dataset.n_x, model, t)
    windows = training_windows(smoke, "gru")
    train_fit(m, windows, t, progress=False)
    assert m.opt.param_groups[0]["lr"] == pytest.approx(t.lr * lr_factor("cosine", 1, 2))
    seen = _step_sizes_seen(RegressorPlan, monkeypatch)
    second_stage(m, windows, t, 3, 4e-4, None, {"progress": False})
    firsts = sorted({s["opt"] for s in seen}, reverse=True)
    assert firsts == pytest.approx([4e-4 * lr_factor("cosine", e, 3) for e in range(3)])


def test_min_source_batches_adds_epochs_to_a_small_table_only():
    from dsvb_pyro.training.loop import planned_epochs

    t = with_overrides(get_preset("smoke"), train={"epochs": 2, "min_source_batches": 10, "batch_size": 32}).train
    assert planned_epochs(t, 3 * 32) == 4  # 2 epochs of 3 batches fall short of 10: 4 epochs of 3 make 12
    assert planned_epochs(t, 3 * 32 - 5) == 4  # a last, partial batch counts as one
    assert planned_epochs(t, 5 * 32) == 2 and planned_epochs(t, 50 * 32) == 2  # enough batches: the preset's epochs
    assert planned_epochs(with_overrides(get_preset("smoke"), train={"epochs": 2}).train, 1) == 2  # 0: exactly `epochs`
    # the simulated finger's `fast` runs are untouched: 25 epochs of its 2982 source windows are 600 batches
    assert planned_epochs(get_preset("fast").train, 2982) == get_preset("fast").train.epochs == 25
    assert planned_epochs(get_preset("fast").train, 219) == 300  # the arm table of docs/data.md
    with pytest.raises(Exception, match="min_source_batches must be >= 0"):
        with_overrides(get_preset("smoke"), train={"min_source_batches": -1})


@pytest.mark.parametrize("method", ["gru", "dsvb-gru"])
def test_min_source_batches_gives_every_method_the_same_epochs_and_resumes_exactly(
    smoke, tmp_path, monkeypatch, method
):
    from dsvb_pyro.training.loop import planned_epochs

    train = {"epochs": 1, "min_source_batches": 5}
    full = Estimator(method, seed=2, train=train).fit(smoke, run=tmp_path / "full", progress=False)
    n_source = smoke.windows.n_source
    epochs = planned_epochs(full.preset.train, n_source)
    assert (
        epochs == -(-5 // -(-n_source // smoke.preset.train.batch_size)) > 1
    )  # the smoke table: a few batches per epoch
    assert len(full.fit_state.history) == epochs == full.meta["epochs_completed"]
    cls = DSVBPlan if method == "dsvb-gru" else RegressorPlan
    per_epoch = full.fit_state.history[0]["steps"]
    _interrupted(
        monkeypatch,
        cls,
        per_epoch,  # killed in the second epoch
        lambda: Estimator(method, seed=2, train=train).fit(smoke, run=tmp_path / "cut", progress=False),
    )
    resumed = Estimator(method, seed=2, train=train).fit(smoke, run=tmp_path / "cut", resume=True, progress=False)
    a, b = _params(full), _params(resumed)
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_a_second_stage_trains_exactly_its_own_epochs(smoke):
    """gru-ft's fine-tuning runs finetune_epochs, however few batches they are: the minimum is the main stage's."""
    est = Estimator(
        "gru-ft", seed=0, train={"epochs": 1, "min_source_batches": 4, "target_label_s": 20.0, "finetune_epochs": 1}
    )
    est.fit(prepare(smoke.dataset, smoke.scenario, est.settings(smoke.preset)), progress=False)
    assert len(est.fit_state.history) == 1  # the fine-tuning stage alone is the last fit_state


def _counting(smoke):
    """A method whose one weight is the number of steps taken (one step per epoch: the batch holds every window),
    and its training windows."""

    class Counting:
        name = "gru"

        def __init__(self):
            self.w = torch.nn.Linear(1, 1)
            torch.nn.init.zeros_(self.w.bias)
            self.modules, self.optimizers = {"net": self.w}, {}

        def train_step(self, b):
            with torch.no_grad():
                self.w.bias += 1.0
            return {"loss": 0.0}

    train = smoke.windows.subset(np.flatnonzero(smoke.windows.domain == 1))
    return Counting(), train


@pytest.mark.parametrize("share, expected", [(0.0, 10.0), (0.3, 9.0), (1.0, 5.5), (0.01, 10.0)])
def test_average_last_ends_at_the_mean_of_the_last_epochs_weights(smoke, share, expected):
    """After epoch e the weight is e: averaging the last 30 % of 10 epochs ends at mean(8, 9, 10) = 9, all of
    them at 5.5, a share below one epoch at the last weights, and 0 (off) at the last weights too."""
    from dsvb_pyro.config import TrainConfig
    from dsvb_pyro.training.loop import fit

    m, train = _counting(smoke)
    state = fit(m, train, TrainConfig(epochs=10, batch_size=len(train), average_last=share), progress=False)
    assert float(m.w.bias.detach()) == pytest.approx(expected)
    assert state.n_averaged == (0 if share == 0 else max(1, round(share * 10)))


def test_average_last_resumed_mid_run_equals_uninterrupted(smoke, tmp_path, monkeypatch):
    """The running mean is in the checkpoint: a run killed inside the averaged epochs ends at the same weights."""
    train = {"epochs": 4, "average_last": 0.5}
    full = Estimator("gru", seed=1, train=train).fit(smoke, run=tmp_path / "full", progress=False)
    plain = Estimator("gru", seed=1, train={"epochs": 4}).fit(smoke, progress=False)
    n_batches = full.fit_state.history[0]["steps"]
    _interrupted(
        monkeypatch,
        RegressorPlan,
        3 * n_batches + 1,  # in the fourth epoch, after the third (averaged) one's checkpoint
        lambda: Estimator("gru", seed=1, train=train).fit(smoke, run=tmp_path / "cut", progress=False),
    )
    assert load_checkpoint(tmp_path / "cut" / "checkpoint.pt")["state"]["n_averaged"] == 1
    resumed = Estimator("gru", seed=1, train=train).fit(smoke, run=tmp_path / "cut", resume=True, progress=False)
    a, b, c = _params(full), _params(resumed), _params(plain)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert any(not torch.equal(a[k], c[k]) for k in a)  # the average is not the last weights


@pytest.mark.parametrize("method", ["dsvb-gru", "gru"])
def test_average_last_with_validation_ends_at_the_better_of_the_average_and_the_best_epoch(smoke, method):
    from dsvb_pyro.training.loop import load_weights, validation_rmse

    est = Estimator(method, seed=0, train={"epochs": 4, "val_share": 0.25, "average_last": 0.5})
    prep = prepare(smoke.dataset, smoke.scenario, est.settings(smoke.preset))
    est.fit(prep, progress=False)
    st, val = est.fit_state, prep.val_windows
    assert st.averaged is not None and st.best_weights is not None and st.n_averaged == 2
    final = validation_rmse(est.plan, val)
    load_weights(est.plan, st.averaged)
    averaged = validation_rmse(est.plan, val)
    assert final == pytest.approx(min(averaged, st.best_val), rel=1e-6)


def test_average_last_out_of_range_is_refused():
    from dsvb_pyro.config import ConfigError, TrainConfig

    with pytest.raises(ConfigError, match=r"average_last must be a share of the epochs in \[0, 1\], got 1.5"):
        TrainConfig(average_last=1.5)


def test_predict_table_is_one_row_per_sample_in_physical_units_and_needs_a_fitted_model(smoke):
    import pandas as pd

    from dsvb_pyro import predict_states
    from dsvb_pyro.estimator import NotFittedError

    with pytest.raises(NotFittedError, match="not fitted"):
        Estimator("dsvb+").predict_table(smoke.dataset)
    est = Estimator("dsvb+", seed=0).fit(smoke, progress=False)
    table = est.predict_table(smoke.dataset, levels=(50.0, 90.0))
    rec = smoke.dataset.get("osc_tip_30", "Test")
    rows = table[(table["configuration"] == "osc_tip_30") & (table["split"] == "Test")]
    assert len(rows) == len(rec.x)
    name = smoke.dataset.state_names[0]
    assert (rows[f"{name}_lo_50"] >= rows[f"{name}_lo_90"]).all() and (
        rows[f"{name}_hi_50"] <= rows[f"{name}_hi_90"]
    ).all()
    pd.testing.assert_frame_equal(table, predict_states(est, smoke.dataset, levels=(50.0, 90.0)))
