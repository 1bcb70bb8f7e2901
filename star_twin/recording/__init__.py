"""Recording: what a run leaves behind, written as it goes, and read back.

Holds ``log.csv`` (``runlog``), the rerun recorder (``recorder``) and its reader
(``reader``), and the viewer launch with analytics off (``replay``).

May import: core, numpy, rerun. Imports no other star_twin package.
"""
