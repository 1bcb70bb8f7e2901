"""Offscreen rendering: EGL by default, even when mujoco was imported first."""
import os
import subprocess
import sys


def _run(code: str, env_extra: dict) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env.update(env_extra)
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)


RENDER = ("import mujoco\n"
          "from star_twin.core.config import load_config\n"
          "from star_twin.twin.plant import Twin\n"
          "from star_twin.twin.devices import SimCamera\n"
          "img = SimCamera(Twin(load_config())).render_gray()\n"
          "print(img.shape, int(img.max()))\n")


def test_renders_when_mujoco_is_imported_first_with_mujoco_gl_unset():
    r = _run(RENDER, {})
    assert r.returncode == 0, r.stderr
    assert "(480, 640) 237" in r.stdout


def test_no_gl_gives_one_clear_error():
    code = ("from star_twin.cli import main\n"
            "import sys; sys.exit(main(['render', '--out', '/tmp/never.png']))\n")
    r = _run(code, {"MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "nonexistent_platform"})
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [l for l in r.stderr.strip().splitlines() if "warn" not in l.lower()]
    assert len(lines) == 1 and "install EGL" in lines[0] and "Traceback" not in r.stderr


FOVY_SCENE = """
<mujoco model="fovy_check">
  <visual><global offwidth="160" offheight="120"/><headlight active="0"/></visual>
  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="plate" type="box" size="0.3 0.2 0.01" pos="0.1 -0.05 0" rgba="1 1 1 1"/>
    <geom name="tilted" type="box" size="0.05 0.3 0.01" pos="-0.2 0.1 0.02" euler="0 0 0.4" rgba="0.5 0.5 0.5 1"/>
    <camera name="eye" pos="0 0 1.5" fovy="50"/>
  </worldbody>
</mujoco>
"""


def test_region_render_of_a_fovy_camera_equals_the_crop():
    """A camera without sensor size: MuJoCo derives its frustum width from the viewport,
    which the region would change; the renderer fixes it from the whole image first."""
    import mujoco
    import numpy as np

    from star_twin.twin.gl import OffscreenRenderer

    model = mujoco.MjModel.from_xml_string(FOVY_SCENE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    r = OffscreenRenderer(model, 120, 160)
    try:
        cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "eye")
        opt = mujoco.MjvOption()
        full = r.render_rgba(data, cam, opt).copy()
        assert full[..., 0].min() < 50 and full[..., 0].max() > 200      # edges in view
        for c0, r0, c1, r1 in [(10, 20, 150, 60), (0, 0, 160, 120), (80, 60, 160, 120)]:
            np.testing.assert_array_equal(r.render_rgba(data, cam, opt, region=(c0, r0, c1, r1)),
                                          full[r0:r1, c0:c1])
    finally:
        r.close()
