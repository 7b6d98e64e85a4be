"""dsvb_pyro: DSVB (domain-adaptable sequential variational Bayes) for soft-robot state inference, in Pyro."""

__version__ = "0.3.3"
