"""The registry of methods: every label is computed back from its trainer and settings, and
the command lines and the estimator name a model the same way."""

import pytest

from dsvb_pyro.config import ConfigError, TrainConfig
from dsvb_pyro.estimator import Estimator, NotFittedError
from dsvb_pyro.methods import ALL_LABELS, FIT_CHOICES, REGISTRY, fit_label, get_spec
from dsvb_pyro.training.trainers import label_of


@pytest.mark.parametrize("label", list(REGISTRY))
def test_each_label_is_given_back_by_its_trainer_and_settings(label):
    spec = REGISTRY[label]
    assert label_of(spec.trainer, spec.rnn, TrainConfig(**spec.train)) == label
    assert Estimator(label).label == label


def test_fit_choices_name_registered_labels():
    for choice in FIT_CHOICES:
        for rnn in ("gru", "lstm"):
            assert fit_label(choice, rnn) in ALL_LABELS
    assert fit_label("dsvb", "lstm") == "dsvb-lstm" and fit_label("oracle", "lstm") == "oracle-gru"


def test_a_short_name_and_its_label_name_the_same_method_in_fit_experiment_and_the_estimator():
    from dsvb_pyro.experiment import build_parser as experiment_parser
    from dsvb_pyro.fit import build_parser as fit_parser

    assert Estimator("dsvb+").label == "dsvb+-gru" and Estimator("oracle").label == "oracle-gru"
    assert fit_parser().parse_args(["--method", "dsvb+-gru", "dsvb+"]).method == ["dsvb+-gru", "dsvb+"]
    assert [fit_label(m, "lstm") for m in ("dsvb+-gru", "dsvb+")] == ["dsvb+-gru", "dsvb+-lstm"]
    methods = experiment_parser().parse_args(["--methods", "dsvb+", "dann-ft", "gru-ft"]).methods
    assert methods == ["dsvb+-gru", "dann-gru-ft", "gru-ft"]
    with pytest.raises(ConfigError, match=r"unknown method 'dsvb\+\+'.*short names dsvb, dsvb\+"):
        Estimator("dsvb++")


def test_settings_given_by_the_user_name_the_model_they_make():
    """`fit --method dsvb --set posterior_label_weight=3` trains DSVB+; `dsvb+` with alpha 0 is the paper's DSVB."""
    assert Estimator("dsvb-gru", train={"posterior_label_weight": 3.0}).label == "dsvb+-gru"
    assert Estimator("dsvb+-gru", train={"posterior_label_weight": 0.0}).label == "dsvb-gru"
    assert Estimator("dsvb-lstm", train={"adv_weight": 0.0}).label == "dsvb-lstm-nodat"


def test_unknown_labels_and_unfitted_use_are_refused_with_the_choices():
    with pytest.raises(ConfigError, match="unknown method 'dsvb-rnn'; choose from gru, lstm, dsvb-gru"):
        get_spec("dsvb-rnn")
    with pytest.raises(NotFittedError, match="not fitted: call fit"):
        Estimator("gru").predict([[0.0]])


def test_fit_names_its_run_folders_by_label_and_refuses_one_model_twice(tmp_path, capsys):
    import json

    from dsvb_pyro import fit

    out = tmp_path / "run"
    args = ["--preset", "smoke", "--epochs", "1", "--target-labels", "3", "--no-progress", "--out", str(out)]
    assert fit.main([*args, "--method", "dsvb+", "gru-ft", "oracle", "dsvb+-ft"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["results"]) == {"dsvb+-gru", "gru-ft", "oracle-gru", "dsvb+-gru-ft"}
    assert all((out / label / "model.pt").is_file() for label in metrics["results"])
    assert Estimator.load(out / "dsvb+-gru").net.posterior_label_weight == 100.0  # dsvb+ means alpha 100
    capsys.readouterr()
    assert fit.main([*args, "--method", "dsvb", "dsvb+", "--set", "posterior_label_weight=3", "--overwrite"]) == 3
    assert "names one model twice (dsvb+-gru, dsvb+-gru)" in capsys.readouterr().err


def test_fit_label_scale_lr_schedule_and_average_last_reach_the_saved_model(tmp_path):
    from dsvb_pyro import fit

    out = tmp_path / "run"
    assert (
        fit.main(
            [
                "--preset",
                "smoke",
                "--epochs",
                "1",
                "--no-progress",
                "--out",
                str(out),
                "--method",
                "dsvb",
                "--set",
                "label_scale=0.2",
                "--set",
                "lr_schedule=cosine",
                "--set",
                "average_last=0.5",
            ]
        )
        == 0
    )
    loaded = Estimator.load(out / "dsvb-gru")
    assert loaded.preset.train.label_scale == 0.2 and loaded.net.label_scale == 0.2
    assert loaded.preset.train.lr_schedule == "cosine" and loaded.preset.train.average_last == 0.5


def test_fit_labels_after_pretraining_for_the_adapted_dsvb_only(tmp_path, capsys):
    import json

    from dsvb_pyro import fit

    out = tmp_path / "run"
    args = ["--preset", "smoke", "--epochs", "1", "--no-progress", "--out", str(out)]
    assert (
        fit.main(
            [
                *args,
                "--method",
                "dsvb+-ft",
                "--target-labels",
                "3",
                "--set",
                "label_select=uncertain",
                "--set",
                "pretrain_labels=false",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "uncertain (chosen after the zero-shot first stage of dsvb+-ft)" in printed
    model = Estimator.load(out / "dsvb+-gru-ft")
    assert model.preset.train.pretrain_labels is False and model.meta["target_labels"]["select"] == "uncertain"
    assert json.loads((out / "metrics.json").read_text())["results"]["dsvb+-gru-ft"]
    assert fit.main([*args, "--method", "dsvb+-ft", "--set", "pretrain_labels=false", "--overwrite"]) == 3
    assert "--set pretrain_labels needs --target-labels" in capsys.readouterr().err
    assert (
        fit.main([*args, "--method", "gru", "--target-labels", "3", "--set", "pretrain_labels=false", "--overwrite"])
        == 3
    )
    assert "changes dsvb+-ft only" in capsys.readouterr().err
