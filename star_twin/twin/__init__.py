"""The MuJoCo twin of STAR: model loading, plant, simulated devices (the Sim* port adapters).

May import: star_twin.core, star_twin.vision (the target and camera geometry, one source
of truth), mujoco, numpy; never session, hil, analysis or cli. This package (and only
it, with ``star_twin.hil``) imports mujoco. Importing it sets
MUJOCO_GL to ``egl`` when unset, before mujoco loads (see :mod:`star_twin.twin.gl`).
"""
import os

os.environ.setdefault("MUJOCO_GL", "egl")
