"""The `preset` column of the grid's CSV: a preset's name and the ``--set`` overrides it ran with.

``fast+adv_weight=10.0+scaling=paper`` is the preset `fast` with two settings changed;
:func:`resolve_preset` turns such a label back into the Preset the run trained with.
"""

from __future__ import annotations

import dataclasses

from ..config import ConfigError, ModelConfig, TrainConfig, get_preset, parse_assignments, with_overrides
from . import ExperimentError


def preset_label(name: str, overrides: dict | None = None) -> str:
    """The `preset` column of a run: the preset's name, then `+field=value` per training override (sorted)."""
    return "+".join([name, *(f"{k}={v}" for k, v in sorted((overrides or {}).items()))])


def _override_fields() -> dict:
    """Settings `--set` may change: name -> (section, default). `rnn` is the method's, not a setting."""
    fields = {}
    for section, cls in (("model", ModelConfig), ("train", TrainConfig)):
        defaults = cls()
        for f in dataclasses.fields(cls):
            if f.name != "rnn" and not isinstance(getattr(defaults, f.name), tuple):
                fields[f.name] = (section, getattr(defaults, f.name))
    return fields


def parse_overrides(items) -> dict:
    """`["adv_weight=10", "decoder_memory=false"]` -> {"adv_weight": 10.0, "decoder_memory": False},
    typed as the TrainConfig / ModelConfig fields they name."""
    defaults = {k: default for k, (_, default) in _override_fields().items()}
    try:
        return parse_assignments(items, defaults, "a training or model setting")
    except ConfigError as exc:
        raise ExperimentError(str(exc)) from None


def split_overrides(over: dict) -> dict:
    """{"adv_weight": 10.0, "decoder_memory": False} -> {"train": {...}, "model": {...}} for config.with_overrides."""
    fields = _override_fields()
    out = {"model": {}, "train": {}}
    for k, v in over.items():
        out[fields[k][0]][k] = v
    return out


def resolve_preset(label: str):
    """The Preset a `preset` column names: `fast`, or `fast+adv_weight=10.0+...` (see :func:`preset_label`)."""
    name, *items = label.split("+")
    base = get_preset(name)
    over = parse_overrides(items)
    return with_overrides(base, **split_overrides(over)) if over else base


def train_overrides(label: str) -> dict:
    """The training settings a preset label changes (`fast+adv_weight=10.0` -> {"adv_weight": 10.0}). The grid
    hands them to the Estimator, where they take precedence over a method's own settings, as `fit`'s options
    do: `--set posterior_label_weight=100` trains `dsvb+-gru` at alpha 100, not at the method's alpha."""
    _, *items = label.split("+")
    return split_overrides(parse_overrides(items))["train"]


def check_overrides(label: str, methods) -> None:
    """Refuse a preset label whose overrides undo a setting that makes one of `methods` what it is
    (`--set adv_weight=10` with `dsvb-gru-nodat`, `--set posterior_label_weight=0` with `dsvb+-gru`):
    the CSV's method column would name a model that was not trained. Also checks the label itself."""
    from ..methods import REGISTRY  # the registries need nothing of this module: imported late, no cycle
    from ..training.trainers import label_of

    preset, over = resolve_preset(label), train_overrides(label)
    for method in methods:
        spec = REGISTRY.get(method)
        if spec is None:  # an unknown method fails in its own run, which the grid reports and goes on
            continue
        own = {k: v for k, v in spec.train.items() if k in over}
        trained = label_of(spec.trainer, spec.rnn, with_overrides(preset, train={**spec.train, **over}).train)
        if own and trained != method:
            changed = ", ".join(f"{k}={over[k]} (the method's own: {v})" for k, v in own.items())
            instead = f"run {trained} or drop the --set" if trained in REGISTRY else "drop the --set"
            raise ExperimentError(f"--set {changed} would train {method} as {trained}: {instead}")


def figure_tag(preset: str) -> str:
    """A preset label as it appears in figure names: without the grid's default ``scaling=paper``."""
    return "+".join(part for part in preset.split("+") if part != "scaling=paper")
