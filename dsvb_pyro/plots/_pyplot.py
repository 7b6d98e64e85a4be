"""The one way the figure modules get pyplot."""

from __future__ import annotations


def pyplot():
    """Import pyplot lazily, so that importing :mod:`dsvb_pyro.plots` stays cheap.

    matplotlib falls back to Agg where there is no display.
    """
    import matplotlib.pyplot as plt

    return plt
