"""The reproduction of the paper: its cases, its claims as verdicts, and the report.

Modules
-------
cases
    The runs ``fpt-cosim reproduce`` makes (the paper's cases, the well-posed
    variant, the trade-off and sensitivity studies), how they are chosen, and
    the named stages that make them (``reproduce``).
driver
    How the stages run: the output folder, the worker pool (the sweep's
    executors), signals, and ``reproduce.json``'s record of the stages done.
runs
    The run folders as the reproduction reads them (settings, data, metrics).
claims
    Every claim of the paper as data with a verdict computed from run folders.
exact
    The recorded plans of a run against the exact solution of the same horizons.
nlp_check
    An independent NLP solve of single horizons (scipy), to check the plans.
robustness
    The well-posed variant under model error, noise, disturbances and limits,
    adaptivity on and off, as sweeps.
report
    ``report.md`` and ``report.html`` from the run folders and the verdicts.
"""
