"""DSVB's warm start: a supervised stage of the posterior filter on the labelled windows, then the full
objective on every window for a share of the epochs at its own step size (training.stages.warm_start)."""

import pytest
import torch

from dsvb_pyro.config import ConfigError, TrainConfig, get_preset
from dsvb_pyro.data.scenarios import get_scenario
from dsvb_pyro.data.simulator import ensure_simulated
from dsvb_pyro.estimator import Estimator
from dsvb_pyro.training.dsvb_plan import DSVBPlan
from dsvb_pyro.training.loop import planned_epochs
from dsvb_pyro.training.pipeline import prepare
from dsvb_pyro.training.trainers import training_windows

WARM = {"warm_start": True, "joint_share": 0.5, "epochs": 4}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    ds = ensure_simulated(tmp_path_factory.mktemp("psf"), seed=0, train_len=600, test_len=200, progress=False)
    return prepare(ds, get_scenario(1), get_preset("smoke"))


def _batch(windows, n=16):
    return {
        "y": torch.as_tensor(windows.y[:n]),
        "x": torch.as_tensor(windows.x[:n]),
        "mask": torch.as_tensor(windows.mask[:n]),
        "domain": torch.as_tensor(windows.domain[:n]),
    }


def test_the_supervised_step_fits_the_mean_path_and_leaves_the_discriminator_alone(smoke):
    ds = smoke.dataset
    plan = DSVBPlan(ds.n_y, ds.n_x, smoke.preset.model, smoke.preset.train)
    plan.supervised = True
    assert not plan.mixes_domains  # its batches are the regressors' (labelled windows alike)
    b = _batch(training_windows(smoke, "gru"))
    disc = {k: v.clone() for k, v in plan.net.discriminator.state_dict().items()}

    def mean_path_mse():
        with torch.no_grad():
            loc = plan.net.vrnn.filter(b["y"], sample=False)[0]
        return float(((loc - b["x"]) ** 2).mean())

    before = mean_path_mse()
    for _ in range(100):
        out = plan.train_step(b)
    assert set(out) == {"loss", "mse", "y_nll"}
    assert mean_path_mse() < 0.5 * before, (mean_path_mse(), before)
    assert all(torch.equal(v, plan.net.discriminator.state_dict()[k]) for k, v in disc.items())
    plan.supervised = False
    assert plan.mixes_domains


def test_the_prior_term_of_the_supervised_step_leaves_the_filters_update_alone(smoke):
    """The prior learns on the detached path beside the regression; clipped apart, its gradient cannot
    shrink the filter's. A clip norm small enough to bind makes one global norm fail this."""
    ds = smoke.dataset
    b = _batch(training_windows(smoke, "gru"))
    train = smoke.preset.train.replace(clip_norm=1e-3)

    def one_step(nll):
        torch.manual_seed(0)
        plan = DSVBPlan(ds.n_y, ds.n_x, smoke.preset.model, train)
        plan.supervised, plan.supervised_nll = True, nll
        plan.train_step(b)
        return plan.net.vrnn

    with_prior, without = one_step((0.0, 1.0, 0.0)), one_step((0.0, 0.0, 0.0))
    prior = {n for n, _ in with_prior.named_parameters() if n.startswith("prior.")}
    assert prior
    rest = {n: p for n, p in without.named_parameters() if n not in prior}
    assert all(torch.equal(p, rest[n]) for n, p in with_prior.named_parameters() if n in rest)
    moved = dict(without.named_parameters())
    assert any(not torch.equal(p, moved[n]) for n, p in with_prior.named_parameters() if n in prior)


def test_warm_start_trains_the_gru_budget_then_a_share_of_the_epochs_at_joint_lr(smoke, monkeypatch):
    est = Estimator("dsvb+-gru", seed=0, train=WARM)
    prep = prepare(smoke.dataset, smoke.scenario, est.settings(smoke.preset))
    seen = []  # (supervised, windows, step size) of every step
    step = DSVBPlan.train_step

    def spy(self, b):
        seen.append((self.supervised, int(b["domain"].sum()), len(b["domain"]), self.opt.param_groups[0]["lr"]))
        return step(self, b)

    monkeypatch.setattr(DSVBPlan, "train_step", spy)
    est.fit(prep, progress=False)
    stages = [r["stage"] for r in est.history]
    t = prep.preset.train
    n_source = int((prep.windows.domain == 1).sum())
    joint = round(0.5 * planned_epochs(t, n_source))
    assert stages == ["warm-start"] * planned_epochs(t, n_source) + ["train"] * joint
    warm = [s for s in seen if s[0]]
    rest = [s for s in seen if not s[0]]
    # the warm stage sees the labelled (source) windows alone, the joint stage both domains at joint_lr
    assert all(src == n for _, src, n, _ in warm) and all(lr == t.lr for *_, lr in warm)
    assert any(src < n for _, src, n, _ in rest) and all(lr == t.joint_lr for *_, lr in rest)
    assert est.meta["epochs_completed"] == len(est.history)


@pytest.mark.parametrize("train", [WARM, {"epochs": 4}], ids=["warm start", "one stage"])
def test_the_expected_time_plans_the_steps_fit_takes_and_times_both_kinds_of_step(smoke, monkeypatch, train):
    """`fit` prints its expected time before it trains: with a warm start, the supervised steps on the
    labelled windows and the joint stage's steps, not the main stage's steps of the full objective."""
    est = Estimator("dsvb+-gru", seed=0, train=train)
    prep = prepare(smoke.dataset, smoke.scenario, est.settings(smoke.preset))
    kinds = []
    step = DSVBPlan.train_step

    def spy(self, b):
        kinds.append(self.supervised)
        return step(self, b)

    monkeypatch.setattr(DSVBPlan, "train_step", spy)
    expected = est.expected_time(prep)
    timed = set(kinds)
    monkeypatch.setattr(DSVBPlan, "train_step", step)
    est.fit(prep, progress=False)
    assert expected["steps"] == est.meta["cost"]["steps"]
    assert timed == ({True, False} if train.get("warm_start") else {False})
    assert expected["seconds"] == pytest.approx(expected["steps"] * expected["s_per_step"])


def test_a_warm_started_run_killed_in_its_joint_stage_resumes_to_the_same_weights(smoke, tmp_path, monkeypatch):
    full = Estimator("dsvb+-gru", seed=1, train=WARM)
    prep = prepare(smoke.dataset, smoke.scenario, full.settings(smoke.preset))
    full.fit(prep, run=tmp_path / "full", progress=False)
    warm_steps = sum(r["steps"] for r in full.history if r["stage"] == "warm-start")
    step, calls = DSVBPlan.train_step, []

    def killed(self, b):
        calls.append(1)
        if len(calls) > warm_steps + 1:
            raise KeyboardInterrupt("simulated interruption")
        return step(self, b)

    monkeypatch.setattr(DSVBPlan, "train_step", killed)
    with pytest.raises(KeyboardInterrupt):
        Estimator("dsvb+-gru", seed=1, train=WARM).fit(prep, run=tmp_path / "cut", progress=False)
    monkeypatch.setattr(DSVBPlan, "train_step", step)
    assert (tmp_path / "cut" / "checkpoint_warm.pt").exists()
    resumed = Estimator("dsvb+-gru", seed=1, train=WARM)
    resumed.fit(prep, run=tmp_path / "cut", resume=True, progress=False)
    a, b = full.plan.net.state_dict(), resumed.plan.net.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


def _filter_distance(plan, anchored):
    now = plan.net.vrnn.filter_parameters()
    with torch.no_grad():
        return float(sum(((p - a) ** 2).sum() for p, a in zip(now, anchored, strict=True)))


def test_the_anchor_holds_the_filter_near_its_warm_start_values_and_leaves_the_prior_free(smoke):
    """Joint steps with a strong anchor end nearer the anchored filter than the same steps without it; the
    prior and the decoder (not anchored) move either way; the loss it reports is the objective's alone."""
    ds = smoke.dataset
    b = _batch(smoke.windows, n=32)
    train = smoke.preset.train.replace(lr=3e-3)

    def joint_steps(weight):
        torch.manual_seed(0)
        plan = DSVBPlan(ds.n_y, ds.n_x, smoke.preset.model, train)
        if weight:
            plan.anchor_filter(weight)
        anchored = [v.clone() for v in plan.anchor[2]] if weight else None
        start = {n: p.detach().clone() for n, p in plan.net.vrnn.named_parameters()}
        out = [plan.train_step(b) for _ in range(30)]
        return plan, anchored, start, out

    free, _, start, out_free = joint_steps(0.0)
    held, anchored, start_held, out_held = joint_steps(1e4)
    assert "anchor" not in out_free[-1] and out_held[-1]["anchor"] >= 0
    free_values = [start[n] for n, _ in free.net.vrnn.named_parameters() if not n.startswith(("prior.", "decoder."))]
    assert _filter_distance(held, anchored) < 0.2 * _filter_distance(free, free_values)
    for name, p in held.net.vrnn.named_parameters():
        if name.startswith(("prior.", "decoder.")):
            assert not torch.equal(p, start_held[name]), name
    # the first step's loss is the ELBO's, not the penalty's (zero there: the parameters start at the anchor)
    assert out_held[0]["loss"] == pytest.approx(out_free[0]["loss"])


def test_a_warm_start_with_an_anchor_pulls_in_the_joint_stage_only(smoke, monkeypatch):
    est = Estimator("dsvb+-gru", seed=0, train={**WARM, "anchor_weight": 10.0})
    prep = prepare(smoke.dataset, smoke.scenario, est.settings(smoke.preset))
    seen = []  # (supervised, anchored) of every step
    step = DSVBPlan.train_step

    def spy(self, b):
        seen.append((self.supervised, self.anchor is not None))
        return step(self, b)

    monkeypatch.setattr(DSVBPlan, "train_step", spy)
    est.fit(prep, progress=False)
    assert {a for s, a in seen if s} == {False} and {a for s, a in seen if not s} == {True}
    assert est.plan.anchor is None  # released after the stage: an adaptation after it moves freely
    assert "anchor" in est.history[-1]


@pytest.mark.parametrize(
    "field,value",
    [("joint_share", 0.0), ("joint_share", float("nan")), ("joint_lr", 0.0), ("anchor_weight", -1.0)],
)
def test_bad_warm_start_settings_are_refused_by_name(field, value):
    with pytest.raises(ConfigError, match=field):
        TrainConfig(**{field: value})


def test_the_trace_benchmark_scores_the_model_after_each_stage(capsys, monkeypatch):
    """benchmarks/warm_start_trace.py: an `after warm start` and an `after joint` line, finite errors, and
    the likelihood weights it was given (restored on the class afterwards by monkeypatch)."""
    import importlib.util
    import re
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "benchmarks"
    monkeypatch.syspath_prepend(str(folder))
    monkeypatch.setattr(DSVBPlan, "supervised_nll", DSVBPlan.supervised_nll)
    spec = importlib.util.spec_from_file_location("warm_start_trace", folder / "warm_start_trace.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main("--preset smoke --threads 1 --nll 1/1/0 --joint-share 0.5 --set posterior_label_weight=10".split())
    out = capsys.readouterr().out
    assert "nll weights (1.0, 1.0, 0.0)" in out
    assert "'posterior_label_weight': 10.0" in out  # a --set alpha is kept, not the recommended 100
    for stage in ("after warm start", "after joint"):
        m = re.search(stage + r", \d+ epochs \(\d+ s\): source (\S+) cm, target (\S+) cm", out)
        assert m and all(float(v) > 0 for v in m.groups()), out
