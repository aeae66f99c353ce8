"""Uncertainty sweeps of the whole design on Dask (``ros2 run pneu_offline sweep``).

Every sample draws the unknown plant and controller parameters, runs the whole design through
the batch closed loop and analyses it with the analysis' own functions (the main-effects ANOVA,
the verdicts on the paper's conclusions, Table 4's Fmax comparison). ``spec`` reads and checks
the spec and draws the samples, ``evaluate`` runs and analyses one sample, ``engine`` runs the
chunks on a Dask cluster (or in this process) into a Parquet dataset, ``summary`` writes
``summary.json`` and ``sweep.html``, ``cli`` is the command. See docs/sweep.md.
"""
