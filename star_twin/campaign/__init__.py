"""Campaigns: many seeded twin runs over what we do not know about the vehicle, on Dask.

Holds:
- :mod:`.spec`: sweep files (``sweeps/*.toml``) and the samples they define, each
  reproducible from the campaign seed and its index (pure, no I/O but reading the file);
- :mod:`.table`: the results table, one CSV row per run, streamed and resumable;
- :mod:`.execute`: the worker function and the Dask driver (``distributed.LocalCluster``
  by default, any scheduler by address);
- :mod:`.verdict`: PASS, FAIL or INCONCLUSIVE from the Wilson interval against the
  minimum, and the samples that would decide it (pure);
- :mod:`.report`: pass probabilities (Wilson intervals), worst samples, histograms and
  the sensitivity ranking, as report.md and report.html;
- :mod:`.errormap`: the estimators' error and lock region over a workspace grid;
The ``sweep`` and ``errormap`` subcommands are in :mod:`star_twin.cli.campaign`.

May import: session (runner, scenario), analysis (the acceptance check),
the twin, the flight code's estimators, dask/distributed, numpy, scipy, matplotlib.
Nothing in vision/, control/, twin/ or hil/ imports this package.
"""
