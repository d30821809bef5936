"""The pan-tilt head checked against physics, its camera and its parametrisation.

Every bound is a measured value plus a stated margin (comments: "measured ...").
"""

import math
import os
import subprocess
import sys
import textwrap

import mujoco
import numpy as np
import pytest

from ecpid.plants import pan_tilt
from ecpid.plants import registry as plants
from ecpid.plants.pan_tilt import aim_angles
from ecpid.resources import models_dir

NAME = "pan_tilt"
DEFAULTS = plants.model_parameters(NAME)
GRAVITY = 9.81


@pytest.fixture(scope="module")
def head():
    return plants.make_plant(NAME)


def dof(plant, joint):
    return int(plant.model.joint(joint).dofadr[0])


def holding_torque(p, tilt):
    """Torque that holds the tilt link against gravity (N m)."""
    return p["tilt_mass"] * GRAVITY * p["com_offset"] * math.cos(tilt)


# -- parametrisation -----------------------------------------------------------


def test_shipped_xml_holds_the_defaults():
    raw = mujoco.MjModel.from_xml_path(str(models_dir() / "pan_tilt.xml"))
    built = plants.build_model(NAME)
    for field in (
        "body_mass", "body_inertia", "body_ipos", "body_pos", "dof_damping",
        "dof_frictionloss", "actuator_ctrlrange", "cam_pos", "cam_quat", "cam_fovy",
    ):
        np.testing.assert_allclose(getattr(raw, field), getattr(built, field), rtol=1e-6, atol=1e-12, err_msg=field)
    assert raw.opt.timestep == built.opt.timestep == pan_tilt.TIMESTEP == 0.001


@pytest.mark.parametrize("params", [{}, {"pan_inertia": 0.5, "tilt_inertia": 0.2, "com_offset": 0.01, "tilt_mass": 3.0}])
def test_inertias_are_the_named_ones(params):
    """The joint-space inertia is the paper's at tilt 0 and varies with tilt as documented."""
    p = {**DEFAULTS, **params}
    plant = plants.make_plant(NAME, params)
    pan, tilt = dof(plant, "pan"), dof(plant, "tilt")
    full = np.zeros((plant.model.nv, plant.model.nv))
    central = pan_tilt.link_inertias(p)["tilt"]
    md2 = p["tilt_mass"] * p["com_offset"] ** 2
    for angle in (0.0, 0.3, -0.8):
        plant.reset(tilt=angle)
        mujoco.mj_fullM(plant.model, plant.data, full)
        c2, s2 = math.cos(angle) ** 2, math.sin(angle) ** 2
        expected_pan = p["pan_inertia"] / 3.0 + central[2] * c2 + central[0] * s2 + md2 * c2
        assert full[pan, pan] == pytest.approx(expected_pan, rel=1e-9)
        assert full[tilt, tilt] == pytest.approx(p["tilt_inertia"], rel=1e-9)
        assert full[pan, tilt] == pytest.approx(0.0, abs=1e-12)
    plant.reset()
    mujoco.mj_fullM(plant.model, plant.data, full)
    assert full[pan, pan] == pytest.approx(p["pan_inertia"], rel=1e-9)


def test_unknown_parameter_lists_the_valid_ones():
    with pytest.raises(ValueError, match="'pan_interia'.*did you mean 'pan_inertia'.*valid parameters:"):
        plants.build_model(NAME, {"pan_interia": 0.3})
    with pytest.raises(ValueError, match="pan_damping must be >= 0"):
        plants.build_model(NAME, {"pan_damping": -0.1})
    with pytest.raises(ValueError, match="com_offset"):
        plants.build_model(NAME, {"com_offset": 0.09, "tilt_mass": 100.0})


def test_limits_damping_friction_and_target_depth_are_applied():
    plant = plants.make_plant(
        NAME,
        {"pan_torque_limit": 3.0, "tilt_torque_limit": 2.0, "pan_frictionloss": 0.05,
         "tilt_damping": 0.9, "target_depth": 4.0},
        timestep=0.002,
    )
    assert plant.actuators == ("pan_torque", "tilt_torque")
    assert plant.actuator_range("pan_torque") == (-3.0, 3.0)
    assert plant.actuator_range("tilt_torque") == (-2.0, 2.0)
    assert plant.model.dof_frictionloss[dof(plant, "pan")] == 0.05
    assert plant.model.dof_damping[dof(plant, "tilt")] == 0.9
    assert plant.model.opt.timestep == 0.002
    assert plant.target_depth == 4.0
    plant.set_target(0.5, -0.25)
    np.testing.assert_allclose(plant.data.mocap_pos[0], np.add(pan_tilt.PIVOT, (4.0, 0.5, -0.25)))
    # Friction loss: a torque below it does not move the head.
    plant.reset()
    plant.data.ctrl[plant.actuator_index("tilt_torque")] = holding_torque(DEFAULTS, 0.0)
    plant.data.ctrl[plant.actuator_index("pan_torque")] = 0.04
    mujoco.mj_step(plant.model, plant.data, nstep=500)
    # MuJoCo's friction loss is a soft constraint: it creeps, measured 1.4e-4 rad in 1 s.
    assert abs(plant.reader("pan")()) < 3e-4
    # Above it, the terminal velocity is (torque - friction) / damping.
    plant.data.ctrl[plant.actuator_index("pan_torque")] = 0.2
    mujoco.mj_step(plant.model, plant.data, nstep=5000)
    assert plant.reader("pan_rate")() == pytest.approx((0.2 - 0.05) / 0.3, rel=0.001)  # measured 5e-5


# -- 4. step response, terminal velocity, gravity -----------------------------------


@pytest.mark.parametrize("axis", ["pan", "tilt"])
@pytest.mark.parametrize("torque", [0.1, -0.5])
def test_torque_step_acceleration_and_terminal_velocity(head, axis, torque):
    model, data = head.model, head.data
    inertia, damping = DEFAULTS[f"{axis}_inertia"], DEFAULTS[f"{axis}_damping"]
    if axis == "tilt":
        model.opt.gravity[:] = 0.0  # the gravity effect is checked on its own below
    try:
        head.reset()
        data.ctrl[:] = 0.0
        data.ctrl[head.actuator_index(f"{axis}_torque")] = torque
        if axis == "pan":  # hold the tilt link level against gravity
            data.ctrl[head.actuator_index("tilt_torque")] = holding_torque(DEFAULTS, 0.0)
        rate = head.reader(f"{axis}_rate")
        early = 0.01  # s, one control period
        mujoco.mj_step(model, data, nstep=round(early / model.opt.timestep))
        accel = rate() / early
        # Exact: w(t) = (T/b)(1 - exp(-b t/I)), so w(0.01)/0.01 is 0.5 % below T/I on
        # both axes (b/I = 1/s); measured -0.55 %; bound 5 % (issue).
        assert accel == pytest.approx(torque / inertia, rel=0.05)
        exact = torque / damping * (1.0 - math.exp(-damping * early / inertia))
        # Against it, the implicit-Euler damping error: measured 5.0e-4 relative.
        assert rate() == pytest.approx(exact, rel=1e-3)
        mujoco.mj_step(model, data, nstep=round(12.0 / model.opt.timestep))  # 12 time constants
        # Measured relative error 6e-6 (exp(-12)); bound 5 % (issue) and 1e-4.
        assert rate() == pytest.approx(torque / damping, rel=0.05)
        assert rate() == pytest.approx(torque / damping, rel=1e-4)
        other = "tilt" if axis == "pan" else "pan"
        assert abs(head.reader(other)()) < 1e-9  # the axes do not couple at tilt 0
    finally:
        model.opt.gravity[:] = (0.0, 0.0, -GRAVITY)
        data.ctrl[:] = 0.0


@pytest.mark.parametrize("params", [{}, {"com_offset": 0.01, "tilt_mass": 3.0}, {"com_offset": -0.005}])
@pytest.mark.parametrize("tilt", [-0.6, 0.0, 0.3, 1.0])
def test_holding_torque_is_m_g_d_cos_tilt(params, tilt):
    p = {**DEFAULTS, **params}
    plant = plants.make_plant(NAME, params)
    model, data = plant.model, plant.data
    plant.reset(tilt=tilt)
    data.qacc[:] = 0.0
    mujoco.mj_inverse(model, data)
    expected = holding_torque(p, tilt)
    # Measured relative error 1e-15 (inverse dynamics); bound 2 % (issue).
    assert data.qfrc_inverse[dof(plant, "tilt")] == pytest.approx(expected, rel=0.02)
    # Applying it holds the head still; without it the head tips forward-down
    # for a positive offset.
    data.ctrl[plant.actuator_index("tilt_torque")] = expected
    mujoco.mj_step(model, data, nstep=2000)
    assert plant.reader("tilt")() == pytest.approx(tilt, abs=1e-9)  # measured 1e-13
    plant.reset(tilt=tilt)
    mujoco.mj_step(model, data, nstep=200)
    assert math.copysign(1.0, plant.reader("tilt_rate")()) == -math.copysign(1.0, p["com_offset"])


# -- 5. camera ---------------------------------------------------------------------


def pinhole_pixel(model, data, camera, point):
    """Pixel (u right, v down, origin top-left) of world ``point`` from the camera model."""
    cam = model.camera(camera).id
    width, height = model.cam_resolution[cam]
    focal = 0.5 * height / math.tan(0.5 * math.radians(model.cam_fovy[cam]))
    local = data.cam_xmat[cam].reshape(3, 3).T @ (point - data.cam_xpos[cam])
    assert local[2] < 0.0  # in front: MuJoCo cameras look along their -z
    return np.array([0.5 * width + focal * local[0] / -local[2], 0.5 * height - focal * local[1] / -local[2]])


TARGETS = [(0.0, 0.0), (2.0, 0.0), (-2.0, 0.0), (0.0, 1.0), (0.0, -1.0), (2.0, 1.0), (-1.5, 0.7)]


@pytest.mark.parametrize("lateral, vertical", TARGETS)
def test_target_projects_to_the_image_centre(head, lateral, vertical):
    model, data = head.model, head.data
    centre = 0.5 * model.cam_resolution[model.camera("head_cam").id]
    depth = head.target_depth
    sensor = model.sensor("target_pixel").adr[0]

    def pixel_at(pan, tilt):
        head.reset(pan=pan, tilt=tilt)
        head.set_target(lateral, vertical)
        mujoco.mj_forward(model, data)
        mine = pinhole_pixel(model, data, "head_cam", data.site_xpos[model.site("target_centre").id])
        np.testing.assert_allclose(mine, data.sensordata[sensor : sensor + 2], atol=1e-9)  # = camprojection
        return mine

    # The paper's desired angles. With pan outside tilt they are exact when the target
    # is level with the pivot or straight ahead; otherwise the tilt needed is
    # atan2(vertical, hypot(depth, lateral)), and the paper's tilt misses the centre
    # by the difference, times the focal length in pixels (1.11 px at (2, 1)).
    paper = pixel_at(math.atan2(lateral, depth), math.atan2(vertical, depth))
    pan_exact, tilt_exact = aim_angles(depth, lateral, vertical)
    focal = centre[1] / math.tan(math.radians(22.5))
    predicted_miss = focal * math.tan(math.atan2(vertical, depth) - tilt_exact)
    assert paper[0] == pytest.approx(centre[0], abs=1e-9)
    assert paper[1] == pytest.approx(centre[1] + predicted_miss, abs=0.02)  # looks too high: target below
    if lateral == 0.0 or vertical == 0.0:
        assert np.abs(paper - centre).max() < 1e-9
    # The exact gimbal angles centre every target (within one pixel; measured 1e-12).
    np.testing.assert_allclose(pixel_at(pan_exact, tilt_exact), centre, atol=1.0)
    np.testing.assert_allclose(pixel_at(pan_exact, tilt_exact), centre, atol=1e-9)


RENDER_SCRIPT = textwrap.dedent(
    """
    import json, math, sys
    import mujoco, numpy as np
    from ecpid.plants import pan_tilt, registry
    head = registry.make_plant("pan_tilt")
    width, height = head.model.cam_resolution[head.model.camera("head_cam").id]
    renderer = mujoco.Renderer(head.model, int(height), int(width))
    out = []
    for lateral, vertical in ((0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (-1.5, -0.7)):
        pan, tilt = pan_tilt.aim_angles(head.target_depth, lateral, vertical)
        head.reset(pan=pan, tilt=tilt)
        head.set_target(lateral, vertical)
        mujoco.mj_forward(head.model, head.data)
        renderer.update_scene(head.data, camera="head_cam")
        image = renderer.render().astype(int)
        red = (image[..., 0] > 150) & (image[..., 1] < 80) & (image[..., 2] < 80)
        rows, cols = np.nonzero(red)
        out.append([int(red.sum()), float(cols.mean() + 0.5), float(rows.mean() + 0.5)])
    print("RESULT" + json.dumps({"size": [int(width), int(height)], "blobs": out}))
    """
)


def render_in_subprocess():
    """Render with the first offscreen backend that works; (result, reasons)."""
    import json

    reasons = []
    for backend in ("egl", "osmesa"):
        env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
        try:
            proc = subprocess.run(
                [sys.executable, "-c", RENDER_SCRIPT], env=env, capture_output=True, text=True, timeout=120
            )
        except subprocess.TimeoutExpired:
            reasons.append(f"{backend}: timed out")
            continue
        lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT")]
        if proc.returncode == 0 and lines:
            return json.loads(lines[-1][len("RESULT") :]), backend
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        reasons.append(f"{backend}: {last[:200]}")
    return None, "; ".join(reasons)


@pytest.mark.slow
def test_rendered_frame_has_the_target_at_the_centre():
    result, info = render_in_subprocess()
    if result is None:
        pytest.skip(f"no offscreen OpenGL backend works here ({info})")
    width, height = result["size"]
    for count, u, v in result["blobs"]:
        # The 0.15 m ball at ~10 m covers ~220 pixels; its centroid is the centre within
        # one pixel. Measured with EGL (Mesa llvmpipe): 0.03 px across, 0.4 px up (the
        # lit upper half passes the colour threshold more often than the shaded lower).
        assert count > 50
        assert abs(u - 0.5 * width) < 1.0 and abs(v - 0.5 * height) < 1.0


# -- plant adapter -------------------------------------------------------------------


def test_reset_sets_the_state_and_readers_follow(head):
    head.reset(pan=0.2, tilt=0.1, pan_rate=-0.3, tilt_rate=0.05)
    values = {s: head.reader(s)() for s in head.signals}
    assert values == {"pan": 0.2, "tilt": 0.1, "pan_rate": -0.3, "tilt_rate": 0.05}
    mujoco.mj_step(head.model, head.data, nstep=10)
    # Readers give the state after the step (qpos), not the sensors' pre-step copy.
    assert head.reader("pan")() == head.data.qpos[head.model.joint("pan").qposadr[0]]
    with pytest.raises(ValueError, match="valid keys: 'pan', 'pan_rate', 'tilt', 'tilt_rate'$"):
        head.reset(yaw=0.1)
    with pytest.raises(ValueError, match="valid signals"):
        head.reader("roll")


def _checked(plant):
    """insane()'s answer, after asserting check() (compiled common case) says the same
    as unstable() or insane()."""
    assert plant.check() == (plant.unstable() or plant.insane())
    return plant.insane()


def test_insane_reasons(head):
    head.reset()
    assert _checked(head) is None and head.check() is None
    head.reset(tilt_rate=500.0)
    assert _checked(head).startswith("tilt spinning absurdly")
    head.reset(pan_rate=-100.5)
    assert _checked(head).startswith("pan spinning absurdly")
    head.reset(pan_rate=-100.0)  # the bound itself is sane
    assert _checked(head) is None
    head.reset()
    head.data.qpos[0] = math.inf
    assert _checked(head).startswith("non-finite")
    head.reset()
