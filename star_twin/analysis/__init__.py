"""Analysis: what a run's log says, and whether it passes.

Holds step-response metrics (``metrics``), plots (``plots``), the acceptance suite
(``suite``, ``report``; ``junit`` for CI), run comparison and plant fitting (``compare``, ``fit``, ``identify``).

May import: core, recording, session, twin (re-flying), control (gains). Imports no cli.
"""
