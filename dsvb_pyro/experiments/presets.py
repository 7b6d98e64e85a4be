"""The `preset` column of the grid's CSV: a preset's name and the ``--set`` overrides it ran with.

``fast+adv_weight=10.0+scaling=paper`` is the preset `fast` with two settings changed;
:func:`resolve_preset` turns such a label back into the Preset the run trained with.
"""

from __future__ import annotations

from ..config import ConfigError, get_preset, parse_settings, with_overrides
from ..config import split_settings as split_overrides
from . import ExperimentError


def preset_label(name: str, overrides: dict | None = None) -> str:
    """The `preset` column of a run: the preset's name, then `+field=value` per training override (sorted)."""
    spell = lambda v: "x".join(map(str, v)) if isinstance(v, tuple) else str(v)  # noqa: E731 - widths as --set takes them
    return "+".join([name, *(f"{k}={spell(v)}" for k, v in sorted((overrides or {}).items()))])


def parse_overrides(items) -> dict:
    """`["adv_weight=10", "decoder_memory=false"]` -> {"adv_weight": 10.0, "decoder_memory": False},
    typed as the TrainConfig / ModelConfig fields they name (config.parse_settings; an ExperimentError)."""
    try:
        return parse_settings(items)
    except ConfigError as exc:
        raise ExperimentError(str(exc)) from None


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
    """A preset label as it appears in figure names: without ``scaling=paper``, the setting of the paper's figures."""
    return "+".join(part for part in preset.split("+") if part != "scaling=paper")
