"""Transfer scenarios: which configurations are the labelled source and which the unlabelled target.

The paper's four (Section III-B):

==  ================  =================================  ================================
#   name              source (labelled)                  target (unlabelled, evaluated)
==  ================  =================================  ================================
1   tip_to_surface    osc_tip_30, rand_tip_30            osc_rand_30, rand_rand_60
2   surface_to_tip    osc_rand_30, rand_rand_60          osc_tip_30, rand_tip_30
3   osc_to_rand       osc_tip_30, osc_rand_30            rand_tip_30, rand_rand_60
4   rand_to_osc       rand_tip_30, rand_rand_60          osc_tip_30, osc_rand_30
==  ================  =================================  ================================

Order matters: the scalers are fitted on the *first* source configuration
(the published code's convention, see :func:`dsvb_pyro.data.scaling.fit_scalers`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .schema import SPLITS, DataError, RobotDataset


def _names(value, what: str) -> tuple[str, ...]:
    if isinstance(value, str):
        value = (value,)
    try:
        names = tuple(str(v) for v in value)
    except TypeError:
        raise DataError(f"scenario {what} must be a list of configuration names; got {value!r}") from None
    return names


@dataclass(frozen=True)
class Scenario:
    """A transfer scenario: labelled ``source`` configurations, unlabelled ``target`` ones."""

    name: str
    source: tuple[str, ...]
    target: tuple[str, ...]
    number: int | None = None

    def __post_init__(self):
        """Refuse an empty source or target, a configuration named twice, or domains that overlap."""
        source = _names(self.source, "source")
        target = _names(self.target, "target")
        if not source:
            raise DataError(f"scenario {self.name!r}: the source list is empty")
        if not target:
            raise DataError(f"scenario {self.name!r}: the target list is empty")
        for what, names in (("source", source), ("target", target)):
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise DataError(f"scenario {self.name!r}: {what} names {dup} more than once")
        both = sorted(set(source) & set(target))
        if both:
            raise DataError(f"scenario {self.name!r}: configurations {both} are both source and target")
        object.__setattr__(self, "source", source)
        object.__setattr__(self, "target", target)

    @property
    def configurations(self) -> tuple[str, ...]:
        """Source then target configurations."""
        return self.source + self.target

    def domain(self, configuration: str) -> str:
        """``"source"`` or ``"target"``."""
        if configuration in self.source:
            return "source"
        if configuration in self.target:
            return "target"
        raise DataError(f"configuration {configuration!r} is in neither source {self.source} nor target {self.target}")

    def configurations_of(self, domains=("source", "target")) -> tuple[str, ...]:
        """Return the configurations of the given domain(s), ``"source"``, ``"target"`` or both (in that order)."""
        if isinstance(domains, str):
            domains = (domains,)
        out: tuple[str, ...] = ()
        for d in domains:
            if d == "source":
                out += self.source
            elif d == "target":
                out += self.target
            else:
                raise DataError(f"unknown domain {d!r}; expected 'source' or 'target'")
        return out

    def check_present(self, dataset: RobotDataset, splits=SPLITS, domains=("source", "target")) -> None:
        """Every configuration of ``domains`` has a recording for each of ``splits``."""
        available = dataset.configurations
        for cfg in self.configurations_of(domains):
            for split in splits:
                if not dataset.has(cfg, split):
                    if cfg not in available:
                        raise DataError(
                            f"scenario {self.name!r} names configuration {cfg!r}, absent from the data set; "
                            f"available configurations: {', '.join(available)}"
                        )
                    raise DataError(
                        f"scenario {self.name!r}: configuration {cfg!r} has no {split!r} split; "
                        f"available configurations: {', '.join(available)}"
                    )

    def validate(self, dataset: RobotDataset) -> Scenario:
        """Check the data set fits the scenario; returns self.

        Every named configuration must be present with a ``Train`` and a ``Test``
        split, and every source configuration needs at least one state label in
        its ``Train`` split.
        """
        self.check_present(dataset)
        unlabelled = [cfg for cfg in self.source if not np.any(dataset.get(cfg, "Train").mask)]
        if unlabelled:
            raise DataError(
                f"scenario {self.name!r}: source configurations without a single label in their Train split: "
                f"{unlabelled}"
            )
        return self

    def describe(self) -> str:
        """Say the scenario in one line: its name, source and target."""
        num = f" (scenario {self.number})" if self.number is not None else ""
        return f"{self.name}{num}: source {', '.join(self.source)} -> target {', '.join(self.target)}"


PAPER_SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("tip_to_surface", ("osc_tip_30", "rand_tip_30"), ("osc_rand_30", "rand_rand_60"), 1),
        Scenario("surface_to_tip", ("osc_rand_30", "rand_rand_60"), ("osc_tip_30", "rand_tip_30"), 2),
        Scenario("osc_to_rand", ("osc_tip_30", "osc_rand_30"), ("rand_tip_30", "rand_rand_60"), 3),
        Scenario("rand_to_osc", ("rand_tip_30", "rand_rand_60"), ("osc_tip_30", "osc_rand_30"), 4),
    )
}


def get_scenario(key) -> Scenario:
    """Return a paper scenario by number or name.

    Parameters
    ----------
    key : int, str or Scenario
        ``1``-``4`` (or ``"1"``), or ``"tip_to_surface"``, ``"surface_to_tip"``, ``"osc_to_rand"``,
        ``"rand_to_osc"``; a Scenario passes through.

    Returns
    -------
    Scenario
        Its name and its source and target configurations of the soft finger.
    """
    if isinstance(key, Scenario):
        return key
    by_number = {s.number: s for s in PAPER_SCENARIOS.values()}
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool) and int(key) in by_number:
        return by_number[int(key)]
    if isinstance(key, str):
        k = key.strip()
        if k.isdigit() and int(k) in by_number:
            return by_number[int(k)]
        if k in PAPER_SCENARIOS:
            return PAPER_SCENARIOS[k]
    choices = ", ".join(f"{s.number} / {s.name!r}" for s in PAPER_SCENARIOS.values())
    raise DataError(f"unknown scenario {key!r}; choices: {choices}")


def custom_scenario(source, target, name: str = "custom") -> Scenario:
    """Make a scenario of your own robot's configurations.

    Parameters
    ----------
    source, target : sequence of str
        The labelled source and the target configurations: non-empty, non-overlapping.
    name : str
        The scenario's name (run folders are named after it).

    Returns
    -------
    Scenario
    """
    return Scenario(name=name, source=_names(source, "source"), target=_names(target, "target"))
