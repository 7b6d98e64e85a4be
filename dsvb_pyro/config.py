"""Configuration: frozen dataclasses and the named presets `paper`, `fast`, `smoke`.

`paper` holds the paper's hyperparameters (Section III-B); `fast` keeps the paper's
network sizes but trains on strided windows for fewer epochs so that a run takes
minutes on two CPU cores; `smoke` is tiny and exists for tests. The training settings come in five
groups (optimisation, windows, adversarial terms, labels, later stages) that `TrainConfig` composes.

This module is long because every setting of a run is defined here with the comment that says what it
does and the check of its range, so that a reader finds every knob (and what `--set NAME=VALUE` may name)
in one file.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field


class ConfigError(ValueError):
    """A bad hyperparameter or preset name; the message names the field and the value."""


#: How the labelled target segments are chosen (data/labelling.py).
LABEL_SELECTIONS = ("first", "random", "uncertain", "diverse")
#: The selections that read a trained DSVB's posterior (active labelling): chosen during or after training.
ACTIVE_LABEL_SELECTIONS = ("uncertain", "diverse")

#: Step-size schedules over the epochs of a training stage (training/loop.lr_factor).
LR_SCHEDULES = ("constant", "cosine")

#: Scaling conventions: name -> (scaler, configurations it is fitted on, clip to [0, 1]).
SCALINGS = {
    "standard": ("standard", "all_source", False),
    "minmax": ("minmax", "all_source", False),
    "paper": ("minmax", "first_source", True),
}


@dataclass(frozen=True)
class ModelConfig:
    """Network sizes (paper, Section III-B). Tuples are hidden-layer widths."""

    rnn: str = "gru"  # "gru" or "lstm": the VRNN memory
    hidden: int = 128  # RNN hidden state h_n
    y_encoding: tuple[int, ...] = (22,)  # measurement encoding phi_y
    # phi_y's layers without the ReLU after them: the memory and the encoder read a linear map of the
    # measurements, as the GRU baseline reads the measurements (docs/model.md, "Option: a linear phi_y")
    linear_y_encoding: bool = False
    x_encoding: tuple[int, ...] = (32,)  # state encoding phi_x
    prior: tuple[int, ...] = (128,)  # f_prior(h_n)
    encoder: tuple[int, ...] = (128, 128)  # f_enc(phi_y(y_n), h_n)
    decoder: tuple[int, ...] = (128, 64)  # f_dec(phi_x(x_n), h_n)
    # The paper's decoder sees h_n (eq. 7a). False: p(y_n | x_n) only, a sensor model of the state
    # alone, so unlabelled windows inform x through the measurements (docs/model.md, "Option: a decoder without
    # memory").
    decoder_memory: bool = True
    disc_hidden: int = 128  # discriminator GRU over the latent sequence
    disc_fnn: tuple[int, ...] = (128,)  # then FNN {128, 1}
    baseline_fnn: tuple[int, ...] = (128,)  # baselines: RNN(128) then FNN {128} to the states
    min_scale: float = 1e-3  # floor on every predicted standard deviation (scaled units)
    # The posterior's memory reads the encoder mean x^_{n-1}, not the drawn x_{n-1}: q(x_1:T | y) is then a
    # Gaussian per step around the mean path, the path the test-time rule runs, and training does not feed the
    # memory noise the size of the posterior std (docs/model.md, "Option: the memory along the mean path").
    feed_mean: bool = False

    def __post_init__(self):
        """Refuse a memory cell other than gru or lstm (ConfigError)."""
        if self.rnn not in ("gru", "lstm"):
            raise ConfigError(f"rnn must be 'gru' or 'lstm', got {self.rnn!r}")


@dataclass(frozen=True)
class OptimConfig:
    """How the optimisers step: batches, step sizes, epochs, the stopping and averaging rules."""

    batch_size: int = 128
    lr: float = 1e-3  # Adam, VRNN and baselines
    # "constant": every epoch at the stage's step size (the paper's); "cosine": epoch e of E at
    # step size * (1 + cos(pi e / E)) / 2, from the full step size down towards 0 (every optimiser of the run)
    lr_schedule: str = "constant"
    epochs: int = 50
    # at least this many batches of source windows (epochs x source windows / batch_size) in the main stage:
    # on a small table an epoch is a few batches, so `epochs` alone would hardly train; every method gets the
    # same epochs, as on the default data (training/loop.planned_epochs; 0 = exactly `epochs`)
    min_source_batches: int = 0
    clip_norm: float = 5.0  # global gradient-norm clipping (the public code's value)
    num_particles: int = 1  # particles N of the ELBO's Monte Carlo estimate
    val_share: float = 0.0  # held-out share of *source* training windows for early stopping
    patience: int = 0  # early-stopping patience in epochs (0 = off)
    # share of each training stage's last epochs whose end-of-epoch weights are averaged into its final
    # weights (tail averaging, which damps where the step noise of the last epochs leaves them; 0: the last).
    # With val_share, the validation windows choose between that average and the best epoch's weights.
    average_last: float = 0.0

    def __post_init__(self):
        """Refuse a setting out of its range (ConfigError)."""
        for name in ("lr", "clip_norm", "val_share"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"{name} must be a finite number, got {getattr(self, name)}")
        for name in ("lr", "clip_norm"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 <= self.val_share < 0.5:  # a share of the source windows held out; most must train
            raise ConfigError(f"val_share must be in [0, 0.5), got {self.val_share}")
        for name in ("batch_size", "epochs"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.min_source_batches < 0:
            raise ConfigError(f"min_source_batches must be >= 0, got {self.min_source_batches}")
        if self.patience < 0:
            raise ConfigError(f"patience must be >= 0, got {self.patience}")
        if not (math.isfinite(self.average_last) and 0.0 <= self.average_last <= 1.0):
            raise ConfigError(f"average_last must be a share of the epochs in [0, 1], got {self.average_last}")
        if self.patience and not self.val_share > 0:
            raise ConfigError(
                "patience needs val_share > 0 (--set val_share=SHARE): early stopping uses source validation only"
            )
        if self.lr_schedule not in LR_SCHEDULES:
            raise ConfigError(f"lr_schedule must be one of {', '.join(LR_SCHEDULES)}, got {self.lr_schedule!r}")


@dataclass(frozen=True)
class WindowConfig:
    """What the networks see: window lengths and strides, and how the data are scaled."""

    seq_len: int = 100  # window length L
    stride: int = 1  # training-window stride s
    eval_stride: int = 1  # stride of test windows (stitched back, paper's convention)
    # "standard": standardised on all source Train data, never clipped (right for any data);
    # "minmax": min-max on the same data, not clipped; "paper": min-max on the first source
    # configuration's Train split, clipped to [0, 1], the paper's published convention
    # (used by the Table I grid). See data/scaling.py.
    scaling: str = "standard"
    # measurement angles (names, comma-separated) each moved by whole turns to within half a turn of its source
    # Train median before scaling, in the model and wherever it reads data: an encoder counted a turn further in
    # another session reads as the same angle (data/scaling.angle_wraps; "": none)
    wrap: str = ""

    @property
    def wrapped_columns(self) -> tuple[str, ...]:
        """The names of `wrap`, in order."""
        return tuple(n.strip() for n in self.wrap.split(",") if n.strip())

    def __post_init__(self):
        """Refuse a length below one sample, an unknown scaling, or a column wrapped twice (ConfigError)."""
        for name in ("seq_len", "stride", "eval_stride"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.scaling not in SCALINGS:
            raise ConfigError(f"scaling must be one of {', '.join(SCALINGS)}, got {self.scaling!r}")
        names = self.wrapped_columns
        if len(set(names)) != len(names):
            raise ConfigError(f"wrap names a column twice: {self.wrap!r}")


@dataclass(frozen=True)
class AdversarialConfig:
    """The domain-adversarial terms: DSVB's discriminator and DANN's domain classifier."""

    adv_weight: float = 1.0  # weight of the adversarial BCE factor (per time step, see docs/model.md)
    disc_lr: float = 1e-3  # the discriminator's own Adam
    # the adversarial factor and the discriminator's step on every k-th optimiser step only, at their weight
    # (1: every step, the paper's); the other steps are the ELBO and the label terms alone
    adv_every: int = 1
    # DANN-GRU: weight of the domain classifier's BCE (its reversal weight rises from 0 to this, the DANN
    # paper's schedule over the training progress)
    domain_weight: float = 1.0
    target_share: float = 0.5  # share of target windows in each DSVB batch

    def __post_init__(self):
        """Refuse a setting out of its range (ConfigError)."""
        for name in ("adv_weight", "disc_lr", "target_share"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"{name} must be a finite number, got {getattr(self, name)}")
        if not self.disc_lr > 0:
            raise ConfigError(f"disc_lr must be > 0, got {self.disc_lr}")
        if not 0.0 <= self.target_share < 1.0:
            raise ConfigError(f"target_share must be in [0, 1), got {self.target_share}")
        if self.adv_every < 1:
            raise ConfigError(f"adv_every must be >= 1 (1: every step), got {self.adv_every}")
        if self.adv_weight < 0:
            raise ConfigError(f"adv_weight must be >= 0, got {self.adv_weight}")
        if not (math.isfinite(self.domain_weight) and self.domain_weight >= 0):
            raise ConfigError(f"domain_weight must be finite and >= 0, got {self.domain_weight}")


@dataclass(frozen=True)
class LabelConfig:
    """What the labels do: DSVB+'s supervision of the encoder, and the labelled target seconds."""

    # alpha: labels supervise the encoder mean too, -alpha * sum(mask * (q_loc - x*)^2) (0: the paper's objective)
    posterior_label_weight: float = 0.0
    # std of the label term: 0 = the prior's learned sigma^x_n (paper eq. (11)); > 0 = this fixed std (scaled
    # units), so that a hard label is met with a better mean, not a wider variance (docs/model.md)
    label_scale: float = 0.0
    # beta: the weight of the KL term where a state is labelled (1: the paper's sELBO). Below 1 the labels, not
    # the prior that does not see y_n, set the encoder mean there (docs/model.md)
    label_kl_weight: float = 1.0
    # A few labelled seconds per target configuration's Train split (data/labelling.py): 0 = none (zero-shot).
    target_label_s: float = 0.0
    # first | random | uncertain (DSVB's posterior std after half the epochs) | diverse (uncertain, typical, spread)
    label_select: str = "first"
    label_segment_s: float = 10.0  # segment length of random, uncertain and diverse selection
    # of each target configuration's labelled seconds, the last this many are held out from training and
    # calibrate the DSVB posterior's std after it (one factor per state group, docs/ppc.md; 0: not calibrated)
    calibration_s: float = 0.0
    # share of every batch drawn from the target windows that hold labelled seconds (0: drawn as any window)
    labelled_share: float = 0.0
    # dsvb-ft: False = the first stage trains zero-shot (no target labels); the labelled seconds are chosen
    # after it (`uncertain`: by its posterior std) and enter in the adaptation alone, as when a model trained
    # on the source and the unlabelled target meets a short labelled recording afterwards
    pretrain_labels: bool = True

    def __post_init__(self):
        """Refuse a setting out of its range, or held-out seconds as long as the labelled ones (ConfigError)."""
        if not (math.isfinite(self.posterior_label_weight) and self.posterior_label_weight >= 0):
            raise ConfigError(f"posterior_label_weight must be finite and >= 0, got {self.posterior_label_weight}")
        if not (math.isfinite(self.label_scale) and self.label_scale >= 0):
            raise ConfigError(
                f"label_scale must be finite and >= 0 (0: the prior's learned std), got {self.label_scale}"
            )
        if not (math.isfinite(self.label_kl_weight) and 0.0 <= self.label_kl_weight <= 1.0):
            raise ConfigError(f"label_kl_weight must be in [0, 1] (1: the paper's KL), got {self.label_kl_weight}")
        if not (math.isfinite(self.target_label_s) and self.target_label_s >= 0):
            raise ConfigError(f"target_label_s must be a finite number of seconds >= 0, got {self.target_label_s}")
        if not (math.isfinite(self.calibration_s) and self.calibration_s >= 0):
            raise ConfigError(f"calibration_s must be a finite number of seconds >= 0, got {self.calibration_s}")
        if self.calibration_s and not self.calibration_s < self.target_label_s:
            raise ConfigError(
                f"calibration_s ({self.calibration_s:g} s) must be below target_label_s ({self.target_label_s:g} s): "
                "the held-out seconds are a part of the labelled ones, and some must be left to train on"
            )
        if self.label_select not in LABEL_SELECTIONS:
            raise ConfigError(f"label_select must be one of {', '.join(LABEL_SELECTIONS)}, got {self.label_select!r}")
        if not (math.isfinite(self.labelled_share) and 0.0 <= self.labelled_share < 1.0):
            raise ConfigError(f"labelled_share must be in [0, 1), got {self.labelled_share}")
        if not (math.isfinite(self.label_segment_s) and self.label_segment_s > 0):
            raise ConfigError(f"label_segment_s must be positive, got {self.label_segment_s}")


@dataclass(frozen=True)
class StageConfig:
    """The stages after (or before) the main one: fine-tuning, adaptation, DSVB's warm start."""

    # gru-ft: after pretraining on the source, this many epochs on the labelled target windows at this step size
    finetune_epochs: int = 25
    finetune_lr: float = 3e-4
    # dsvb-ft: after training, this many epochs on every target window (the labelled seconds with their
    # labels, the rest through the ELBO alone), adversarial term off, at this step size
    # (chosen on the development data between 10 epochs at 1e-4 and 25 at 3e-4: docs/results.md)
    adapt_epochs: int = 25
    adapt_lr: float = 3e-4
    # DSVB: first a supervised stage, the posterior filter along its mean path trained as a regressor on the
    # windows with labels (the GRU's windows and budget; training.stages.warm_start), then the objective on
    # every window for `joint_share` of the main stage's epochs (False: the objective from the first step)
    warm_start: bool = False
    joint_share: float = 1.0
    # the step size of that stage after the warm start (at `lr` it gives most of the supervised fit back)
    joint_lr: float = 1e-4
    # that stage's pull back to the warm start: this weight times the squared distance of the filter's
    # parameters (phi_y, phi_x, memory, encoder) from their values after the warm start, summed, beside the
    # loss per window-step (0: none); it holds the supervised fit the ELBO's terms would give back
    anchor_weight: float = 0.0

    def __post_init__(self):
        """Refuse a setting out of its range (ConfigError)."""
        if not (math.isfinite(self.anchor_weight) and self.anchor_weight >= 0):
            raise ConfigError(f"anchor_weight must be finite and >= 0 (0: no anchor), got {self.anchor_weight}")
        for name in ("finetune_lr", "adapt_lr", "joint_share", "joint_lr"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"{name} must be a finite number, got {getattr(self, name)}")
        for name in ("finetune_lr", "adapt_lr", "joint_lr"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0.0 < self.joint_share <= 10.0:
            raise ConfigError(f"joint_share must be in (0, 10], got {self.joint_share}")
        for name in ("finetune_epochs", "adapt_epochs"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")


#: The groups of the training settings, by the name TrainConfig holds each under.
TRAIN_GROUPS = {
    "optim": OptimConfig,
    "windows": WindowConfig,
    "adversarial": AdversarialConfig,
    "labels": LabelConfig,
    "stages": StageConfig,
}
#: Each training setting's group, group by group.
_GROUP_OF = {f.name: group for group, cls in TRAIN_GROUPS.items() for f in dataclasses.fields(cls)}


class TrainConfig:
    """The training settings: five groups (:data:`TRAIN_GROUPS`), each a frozen dataclass.

    ``TrainConfig(epochs=5, adv_weight=0)`` sets settings by name, whichever group holds them; a group may
    also be given whole (``TrainConfig(optim=OptimConfig(lr=1e-4))``). Every setting reads by its own
    name too (``t.lr`` is ``t.optim.lr``); :meth:`replace` is the copy with some settings changed, and
    :meth:`as_dict` the flat dict that config.json and model files hold. Frozen, hashable and compared
    by value, as the groups are.
    """

    __slots__ = tuple(TRAIN_GROUPS)

    def __init__(self, optim=None, windows=None, adversarial=None, labels=None, stages=None, **settings):
        given = {"optim": optim, "windows": windows, "adversarial": adversarial, "labels": labels, "stages": stages}
        changes: dict[str, dict] = {group: {} for group in TRAIN_GROUPS}
        for name, value in settings.items():
            if name not in _GROUP_OF:
                raise TypeError(f"TrainConfig has no setting {name!r}")
            changes[_GROUP_OF[name]][name] = value
        for group, cls in TRAIN_GROUPS.items():
            base = given[group] if given[group] is not None else cls()
            if not isinstance(base, cls):
                raise TypeError(f"TrainConfig: {group} must be a {cls.__name__}, got {type(base).__name__}")
            object.__setattr__(self, group, dataclasses.replace(base, **changes[group]) if changes[group] else base)

    def __getattr__(self, name: str):
        """Read a setting by its own name from the group that holds it."""
        group = _GROUP_OF.get(name)
        if group is None:
            raise AttributeError(f"TrainConfig has no setting {name!r}")
        return getattr(object.__getattribute__(self, group), name)

    def __setattr__(self, name: str, value) -> None:
        """Refuse: the settings are frozen (:meth:`replace` makes a changed copy)."""
        raise dataclasses.FrozenInstanceError(f"cannot assign to field {name!r}")

    def replace(self, **settings) -> TrainConfig:
        """Return a copy with `settings` changed (unknown names raise TypeError)."""
        return TrainConfig(**{group: getattr(self, group) for group in TRAIN_GROUPS}, **settings)

    def as_dict(self) -> dict:
        """Return every setting by name, group by group (as config.json and model files list them)."""
        return {name: getattr(self, name) for name in _GROUP_OF}

    @staticmethod
    def defaults() -> dict:
        """Return every setting's default by name."""
        return TrainConfig().as_dict()

    def __eq__(self, other) -> bool:
        """Compare by value."""
        return isinstance(other, TrainConfig) and self.as_dict() == other.as_dict()

    def __hash__(self) -> int:
        """Hash by value."""
        return hash(tuple(self.as_dict().items()))

    def __repr__(self) -> str:
        """Name the settings that differ from their defaults."""
        defaults = TrainConfig.defaults()
        changed = ", ".join(f"{k}={v!r}" for k, v in self.as_dict().items() if defaults[k] != v)
        return f"TrainConfig({changed})"

    def __reduce__(self):
        """Pickle by settings (a grid hands presets to its worker processes)."""
        return (_train_config, (self.as_dict(),))


def _train_config(settings: dict) -> TrainConfig:
    return TrainConfig(**settings)


@dataclass(frozen=True)
class DataConfig:
    """Size of the simulated default data set a preset uses when none is given."""

    train_len: int = 15000
    test_len: int = 3000
    sim_seed: int = 0


@dataclass(frozen=True)
class Preset:
    """A named set of hyperparameters: the model's, the training's and the simulated data's."""

    name: str
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    data: DataConfig = field(default_factory=DataConfig)


PRESETS: dict[str, Preset] = {
    "paper": Preset("paper"),
    "fast": Preset(
        "fast",
        # 600 batches: what 25 epochs are on the simulated finger (2982 source windows), so that a
        # smaller table trains as long as the default data do
        train=TrainConfig(stride=10, epochs=25, eval_stride=1, min_source_batches=600),
    ),
    "smoke": Preset(
        "smoke",
        model=ModelConfig(
            hidden=16,
            y_encoding=(8,),
            x_encoding=(8,),
            prior=(16,),
            encoder=(16,),
            decoder=(16,),
            disc_hidden=16,
            disc_fnn=(16,),
            baseline_fnn=(16,),
        ),
        train=TrainConfig(seq_len=20, stride=20, batch_size=32, epochs=2, eval_stride=5),
        data=DataConfig(train_len=600, test_len=200),
    ),
}


def get_preset(name: str) -> Preset:
    """Return a named preset of hyperparameters.

    Parameters
    ----------
    name : {"paper", "fast", "smoke"}
        ``paper``: the paper's (Section III-B); ``fast``: its networks on strided windows, minutes on two
        CPU cores; ``smoke``: tiny, seconds, for tests.

    Returns
    -------
    Preset
        Frozen dataclasses: ``model`` (network sizes), ``train`` (optimisation, windows), ``data``.
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}") from None


def with_overrides(
    preset: Preset, *, model: dict | None = None, train: dict | None = None, data: dict | None = None
) -> Preset:
    """Return a copy of `preset` with some fields replaced (unknown field names raise)."""
    return dataclasses.replace(
        preset,
        model=dataclasses.replace(preset.model, **(model or {})),
        train=preset.train.replace(**(train or {})),
        data=dataclasses.replace(preset.data, **(data or {})),
    )


def parse_assignments(items, defaults: dict, what: str, list_choices: bool = True) -> dict:
    """`--set NAME=VALUE` items -> {name: value}, each typed as its default in `defaults` (bool, int, float).

    Raises ConfigError with one line naming the item at fault; `what` names the kind of
    setting for an unknown name ("a training or model setting"). Ranges are the caller's.
    """
    import difflib

    out = {}
    for item in items or ():
        if "=" not in item:
            raise ConfigError(f"--set expects NAME=VALUE, got {item!r}")
        k, v = (t.strip() for t in item.split("=", 1))
        if k not in defaults:
            close = difflib.get_close_matches(k, defaults, n=1)
            # a name's stem ("stiffnes") is far from its long forms by edit distance: offer those that contain it
            stems = [d for d in defaults if len(k) >= 4 and k.lower().rstrip("s") in d.lower()][:3]
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            if not close and stems:
                hint = f" (did you mean {' or '.join(map(repr, stems))}?)"
            choices = f"; choose from {', '.join(sorted(defaults))}" if list_choices else ""
            raise ConfigError(f"--set {k}: not {what}{hint}{choices}")
        kind = type(defaults[k])
        if kind is tuple:  # layer widths: "128" or "128x64"
            try:
                widths = tuple(int(w) for w in v.lower().split("x"))
            except ValueError:
                raise ConfigError(f"--set {k}={v}: expected layer widths such as 128 or 128x64") from None
            if not widths or min(widths) < 1:
                raise ConfigError(f"--set {k}={v}: every layer width must be >= 1")
            out[k] = widths
            continue
        if kind is bool:
            if v.lower() not in ("1", "true", "yes", "0", "false", "no"):
                raise ConfigError(f"--set {k}={v}: expected true or false")
            out[k] = v.lower() in ("1", "true", "yes")
            continue
        try:
            out[k] = kind(v)
        except ValueError:
            raise ConfigError(f"--set {k}={v}: expected {'an integer' if kind is int else 'a number'}") from None
        if kind is float and not math.isfinite(out[k]):
            raise ConfigError(f"--set {k}={v}: expected a finite number")
    return out


def to_dict(preset: Preset) -> dict:
    """Return `preset` as plain dicts and lists (JSON), as config.json and model files hold it."""
    return {
        "name": preset.name,
        "model": dataclasses.asdict(preset.model),
        "train": preset.train.as_dict(),
        "data": dataclasses.asdict(preset.data),
    }


def from_dict(d: dict) -> Preset:
    """Return the Preset of :func:`to_dict`'s dict.

    Files of older versions are read as they trained; a setting this version lacks is left out.
    """

    def tuples(cls, values):
        kw = {}
        for f in dataclasses.fields(cls):
            if f.name in values:
                v = values[f.name]
                kw[f.name] = tuple(v) if isinstance(v, list) else v
        return cls(**kw)

    train = dict(d.get("train", {}))
    if "scaler_fit" in train and "scaling" not in train:
        # Saved before `scaling` existed: scalers were always clipped, fitted on the first source or all of them.
        train["scaling"] = "paper" if train.pop("scaler_fit") == "first_source" else "minmax"
    known = TrainConfig.defaults()
    return Preset(
        d["name"],
        model=tuples(ModelConfig, d.get("model", {})),
        train=TrainConfig(**{k: v for k, v in train.items() if k in known}),
        data=tuples(DataConfig, d.get("data", {})),
    )


def setting_fields() -> dict:
    """Return the settings ``--set`` may change: name -> (section, default).

    The sections are TrainConfig ("train") and ModelConfig ("model"). `rnn` is the method's, not a
    setting; a tuple-valued field is a network's layer widths (``encoder=128x64``).
    """
    fields = {}
    model = ModelConfig()
    for f in dataclasses.fields(ModelConfig):
        if f.name != "rnn":
            fields[f.name] = ("model", getattr(model, f.name))
    fields.update({name: ("train", default) for name, default in TrainConfig.defaults().items()})
    return fields


def parse_settings(items) -> dict:
    """Parse ``NAME=VALUE`` settings, each typed as the field it names (:func:`setting_fields`).

    ``["adv_weight=10", "decoder_memory=false"]`` -> ``{"adv_weight": 10.0, "decoder_memory": False}``; a
    ConfigError names the item at fault.
    """
    defaults = {k: default for k, (_, default) in setting_fields().items()}
    return parse_assignments(items, defaults, "a training or model setting")


def split_settings(over: dict) -> dict:
    """{"adv_weight": 10.0, "decoder_memory": False} -> {"train": {...}, "model": {...}} for :func:`with_overrides`."""
    fields = setting_fields()
    out = {"model": {}, "train": {}}
    for k, v in over.items():
        out[fields[k][0]][k] = v
    return out
