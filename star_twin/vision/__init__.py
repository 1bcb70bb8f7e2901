"""Flight vision chain: camera model, target, fixed scans, edges, sensitivity, estimators.

Runs on the vehicle. May import: star_twin.core, numpy, scipy, opencv; never mujoco,
serial, or the session, twin, hil, analysis, recording or cli packages
(``tests/test_architecture.py``).
"""
