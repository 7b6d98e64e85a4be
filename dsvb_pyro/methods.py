"""The methods this package trains, in one registry: their labels, what trains them, and their settings.

A *label* names a method everywhere: the `fit` run folder, the grid's CSV `method` column,
the tables, the estimator (``Estimator("dsvb-gru")``). A label is made of

- the *trainer*: ``dsvb`` (the VRNN with its discriminator, models/dsvb.py), ``gru`` / ``lstm``
  (recurrent regressors trained with MSE on labelled elements), ``oracle`` (a GRU that also sees
  every target label: the upper reference), ``gru-ft`` (a GRU pretrained on the source and
  fine-tuned on the labelled target seconds), ``dsvb-ft`` (DSVB, then adapted on every target
  window: the labelled seconds through their labels, the rest through the ELBO), ``dann`` (the GRU
  with a gradient-reversal domain classifier on its hidden states, models/dann.py) and ``dann-ft``
  (DANN, then fine-tuned on the labelled target seconds);
- the memory cell of DSVB (``rnn``), and
- the training settings that make a variant (``train``: e.g. ``adv_weight=0`` for the ablation
  without the adversarial term, ``posterior_label_weight`` for DSVB+).

What each trainer does (its plan, windows and stages) and how it names the model it trains
(``trainers.label_of``: a label computed back from a trainer, a memory cell and the training settings,
so that a model loaded from disk is named exactly as the one that was trained) is in
training/trainers.py.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .config import ConfigError

#: alpha of DSVB+ (labels supervise the encoder mean too, docs/model.md), chosen on the development data
#: (simulator data seed 1 and a development arm table, zero-shot): 100 gave the lower error than 10 and 1000
#: (docs/results.md).
DSVB_PLUS_ALPHA = 100.0


@dataclass(frozen=True)
class MethodSpec:
    label: str
    trainer: str  # what trains it: a name of training/trainers.TRAINERS
    rnn: str  # DSVB's memory cell; the baselines' own cell
    train: dict = field(default_factory=dict)  # TrainConfig fields this method sets
    summary: str = ""


_SPECS = (
    MethodSpec("gru", "gru", "gru", summary="GRU regressor, MSE on the source labels (paper III-B)"),
    MethodSpec("lstm", "lstm", "lstm", summary="LSTM regressor, MSE on the source labels (paper III-B)"),
    MethodSpec("dsvb-gru", "dsvb", "gru", summary="the paper's DSVB with a GRU memory"),
    MethodSpec("dsvb-lstm", "dsvb", "lstm", summary="the paper's DSVB with an LSTM memory"),
    MethodSpec("dsvb-gru-nodat", "dsvb", "gru", {"adv_weight": 0.0}, "DSVB-GRU without the adversarial term"),
    MethodSpec("oracle-gru", "oracle", "gru", summary="GRU given every target label too: the upper reference"),
    MethodSpec(
        "dsvb+-gru",
        "dsvb",
        "gru",
        {"posterior_label_weight": DSVB_PLUS_ALPHA},
        "DSVB-GRU whose labels supervise the encoder mean too",
    ),
    MethodSpec(
        "dsvb+-lstm",
        "dsvb",
        "lstm",
        {"posterior_label_weight": DSVB_PLUS_ALPHA},
        "DSVB-LSTM whose labels supervise the encoder mean too",
    ),
    MethodSpec(
        "gru-ft",
        "gru-ft",
        "gru",
        summary="GRU pretrained on the source, then fine-tuned on the labelled target seconds",
    ),
    MethodSpec(
        "dsvb+-gru-ft",
        "dsvb-ft",
        "gru",
        {"posterior_label_weight": DSVB_PLUS_ALPHA},
        "DSVB+-GRU, then adapted on every target window: labelled seconds by their labels, the rest by the ELBO",
    ),
    MethodSpec(
        "dann-gru",
        "dann",
        "gru",
        summary="the GRU with a gradient-reversal domain classifier on its hidden states (DANN)",
    ),
    MethodSpec("dann-gru-ft", "dann-ft", "gru", summary="DANN-GRU, then fine-tuned on the labelled target seconds"),
)
REGISTRY: dict[str, MethodSpec] = {s.label: s for s in _SPECS}
LABELS = tuple(REGISTRY)
#: Display order of the tables: the paper's (LSTM, DSVB-LSTM, GRU, DSVB-GRU), then the ablations and variants.
DISPLAY_ORDER = (
    "lstm",
    "dsvb-lstm",
    "gru",
    "dsvb-gru",
    "dsvb-gru-nodat",
    "oracle-gru",
    "dann-gru",
    "dsvb+-gru",
    "dsvb+-lstm",
    "gru-ft",
    "dann-gru-ft",
    "dsvb+-gru-ft",
)
#: What the Table I grid runs without --methods: the paper's methods and the two ablations.
TABLE1_METHODS = ("gru", "lstm", "dsvb-gru", "dsvb-lstm", "dsvb-gru-nodat", "oracle-gru")

#: Every label :func:`label_of` can give (the registry's and their -nodat / + variants): the run folders' names.
ALL_LABELS = tuple(
    dict.fromkeys(
        [
            *LABELS,
            *(
                f"dsvb{plus}-{rnn}{nodat}{ft}"
                for plus in ("", "+")
                for rnn in ("gru", "lstm")
                for nodat in ("", "-nodat")
                for ft in ("", "-ft")
            ),
        ]
    )
)

#: The names a run folder's method subfolders may have: every label.
RUN_FOLDERS = ALL_LABELS

#: Short names of labels, everywhere a method is named (`fit --method`, `experiment --methods`,
#: ``Estimator(...)``): DSVB's take the memory cell (`--rnn`, GRU by default), the others name one label.
ALIASES = {
    "dsvb": "dsvb-{rnn}",
    "dsvb+": "dsvb+-{rnn}",
    "dsvb-nodat": "dsvb-{rnn}-nodat",
    "dsvb+-ft": "dsvb+-{rnn}-ft",
    "oracle": "oracle-gru",
    "dann": "dann-gru",
    "dann-ft": "dann-gru-ft",
}
#: `python -m dsvb_pyro.fit --method` choices: the short names first, then every label.
FIT_CHOICES = tuple(dict.fromkeys(("dsvb", "dsvb+", "gru", "lstm", "oracle", "gru-ft", "dsvb+-ft", *ALIASES, *LABELS)))


def resolve_label(name: str, rnn: str = "gru") -> str:
    """A label or a short name (:data:`ALIASES`; DSVB's with memory cell `rnn`) -> the label."""
    if name in REGISTRY:
        return name
    if name in ALIASES:
        return ALIASES[name].format(rnn=rnn)
    raise ConfigError(
        f"unknown method {name!r}; choose from {', '.join(LABELS)} (or the short names {', '.join(ALIASES)})"
    )


def get_spec(label: str) -> MethodSpec:
    """The registry's entry of a label or short name (``dsvb+`` is ``dsvb+-gru``)."""
    return REGISTRY[resolve_label(label)]


def fit_label(choice: str, rnn: str = "gru") -> str:
    """A `fit --method` choice and `--rnn` -> the label: dsvb -> dsvb-gru, dsvb+ -> dsvb+-lstm, oracle -> oracle-gru,
    dsvb+-ft -> dsvb+-gru-ft; a label names itself."""
    return resolve_label(choice, rnn)
