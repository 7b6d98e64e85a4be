"""The settings: TrainConfig composes its five groups, reads and replaces settings by name, and travels
(JSON, pickle) as the flat dict config.json and model files hold."""

import dataclasses
import json
import pickle

import pytest

from dsvb_pyro.config import (
    TRAIN_GROUPS,
    ConfigError,
    OptimConfig,
    TrainConfig,
    from_dict,
    get_preset,
    parse_settings,
    setting_fields,
    to_dict,
    with_overrides,
)


def test_train_config_composes_its_groups_and_reads_each_setting_by_name():
    t = TrainConfig(epochs=3, adv_weight=0.5, seq_len=20)
    assert (t.epochs, t.adv_weight, t.seq_len) == (3, 0.5, 20)
    assert t.optim.epochs == 3 and t.adversarial.adv_weight == 0.5 and t.windows.seq_len == 20
    assert TrainConfig(optim=OptimConfig(lr=1e-4), lr_schedule="cosine").optim == OptimConfig(
        lr=1e-4, lr_schedule="cosine"
    )
    names = [f.name for cls in TRAIN_GROUPS.values() for f in dataclasses.fields(cls)]
    assert len(names) == len(set(names)) and set(names) == set(t.as_dict())  # each setting in one group


def test_train_config_is_frozen_compared_by_value_and_replaced_by_name():
    t = TrainConfig(epochs=3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.epochs = 4
    u = t.replace(epochs=4, label_select="random")
    assert (t.epochs, u.epochs, u.label_select) == (3, 4, "random")
    assert t == TrainConfig(epochs=3) and hash(t) == hash(TrainConfig(epochs=3)) and t != u
    assert repr(t) == "TrainConfig(epochs=3)"
    with pytest.raises(TypeError, match="no setting 'epoch'"):
        t.replace(epoch=4)
    with pytest.raises(AttributeError, match="no setting 'epoch'"):
        t.epoch  # noqa: B018


def test_a_setting_out_of_range_is_refused_by_its_group_with_its_name():
    with pytest.raises(ConfigError, match="val_share must be in"):
        TrainConfig(val_share=0.7)
    with pytest.raises(ConfigError, match="calibration_s .* must be below target_label_s"):
        TrainConfig(target_label_s=10.0, calibration_s=10.0)
    with pytest.raises(ConfigError, match="patience needs val_share"):
        with_overrides(get_preset("smoke"), train={"patience": 2})
    with pytest.raises(ConfigError, match="wrap names a column twice"):
        TrainConfig(wrap="motor3_angle, motor3_angle")
    assert TrainConfig(wrap=" a, b ,").windows.wrapped_columns == ("a", "b")


def test_presets_travel_as_the_flat_dict_of_config_json_and_by_pickle():
    p = with_overrides(get_preset("fast"), train={"adv_weight": 0.0, "warm_start": True})
    d = to_dict(p)
    assert d["train"]["adv_weight"] == 0.0 and "optim" not in d["train"]  # flat, as files have always held it
    assert from_dict(json.loads(json.dumps(d))) == p
    assert pickle.loads(pickle.dumps(p)) == p  # a grid hands presets to its worker processes
    older = json.loads(json.dumps(d))
    older["train"]["max_steps_per_epoch"] = 0  # a setting of older versions, at the value that trains the same
    assert from_dict(older) == p


def test_set_names_every_training_setting_and_each_model_setting():
    fields = setting_fields()
    assert {k for k, (section, _) in fields.items() if section == "train"} == set(TrainConfig.defaults())
    assert parse_settings(["joint_lr=0.001", "decoder_memory=false"]) == {"joint_lr": 0.001, "decoder_memory": False}


def test_set_takes_layer_widths_and_a_grid_label_spells_them_back():
    from dsvb_pyro.experiments.presets import preset_label, resolve_preset

    over = parse_settings(["y_encoding=128", "encoder=128x64"])
    assert over == {"y_encoding": (128,), "encoder": (128, 64)}
    label = preset_label("fast", over)
    assert label == "fast+encoder=128x64+y_encoding=128"
    assert resolve_preset(label).model.y_encoding == (128,) and resolve_preset(label).model.encoder == (128, 64)
    for bad in ("y_encoding=12a", "y_encoding=0", "encoder=128x"):
        with pytest.raises(ConfigError, match="layer width"):
            parse_settings([bad])
