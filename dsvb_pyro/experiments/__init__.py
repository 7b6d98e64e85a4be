"""The Table I grid of `python -m dsvb_pyro.experiment` (the CLI is ``dsvb_pyro/experiment.py``).

- ``presets``: the CSV's `preset` column <-> the Preset a run trains with (``--set`` overrides);
- ``store``: the per-run CSV (columns, resume keys, appending, one data set per CSV) and the run folders;
- ``run``: one (scenario, method, seed) in a worker process: train, save, evaluate, the CSV rows;
- ``executors``: where the runs go: a pool of local processes, or Ray tasks;
- ``grid``: the data the grid reads, the runs still to do, failures, :func:`grid.run_grid`;
- ``paper``: the paper's Table I numbers;
- ``tables``: the summary tables (markdown, LaTeX) from the CSV;
- ``figures``: Fig. 3, Fig. 4 and the training curves from the runs the CSV lists.
"""


class ExperimentError(ValueError):
    """A bad argument of the grid; the message says which."""
