"""Flight control: compensators (eq. 3.3, 3.8), observers, thruster mixing, references, the loop.

Runs on the vehicle. May import: star_twin.core, numpy, scipy; never mujoco, serial, or
the session, twin, hil, analysis, recording or cli packages (``tests/test_architecture.py``).
"""
