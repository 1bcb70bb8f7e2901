"""Sessions: how a run starts, which loop flies it, and where it is written.

Holds scenarios (``scenario``), run folders (``rundir``), the run book and the one
session loop with its two clocks (``loop``: lockstep for the twin, wall for the bench),
the sim run (``runner``) and the HIL run (``hil``).

May import: core, vision, control, twin, hil, recording, analysis.metrics/plots.
Never imported by vision, control, twin or hil.
"""
