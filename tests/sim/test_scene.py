import mujoco
import numpy as np
import pytest

from sim.constants import ALL_JOINTS, FLEXION_JOINTS, HELD_JOINTS, SCALE_RANGE, SHAPES, SIZE_SCALE, SIZES
from sim.episode import EpisodeSpec
from sim.objects import (
    ELEMENT_PREFIX,
    SHELL_GEOMETRY,
    check_scale,
    check_stiffness,
    get_object_model,
    object_joint_ids,
)
from sim.render import grasp_state
from sim.scene import Pose, build_scene, episode_model


@pytest.mark.parametrize(("shape", "n_joints"), [("box", 168), ("cylinder", 192), ("sphere", 218)])
def test_object_joint_count_matches_the_authors_composite(shape, n_joints):
    model = build_scene(shape).model
    assert len(object_joint_ids(model)) == n_joints
    assert model.njnt == n_joints + len(ALL_JOINTS)


def test_hand_has_sixteen_named_position_actuators():
    scene = build_scene("box")
    model = scene.model
    assert model.nu == 16
    names = [model.actuator(i).name for i in range(model.nu)]
    assert sorted(names) == sorted(f"a_{j}" for j in ALL_JOINTS)
    flex = [model.actuator(i).name for i in scene.flexion_actuators]
    assert flex == [f"a_{j}" for j in FLEXION_JOINTS]
    held = [model.actuator(i).name for i in scene.held_actuators]
    assert held == [f"a_{j}" for j in HELD_JOINTS]
    # Position servos, kp = 1, with the joint range as control range.
    for i in range(model.nu):
        assert model.actuator_gainprm[i, 0] == pytest.approx(1.0)
        assert model.actuator_biasprm[i, 1] == pytest.approx(-1.0)
        jid = model.actuator_trnid[i, 0]
        np.testing.assert_allclose(model.actuator_ctrlrange[i], model.jnt_range[jid])


@pytest.mark.parametrize("shape", SHAPES)
def test_sizes_scale_the_object(shape):
    def extent(size):
        model = build_scene(shape, size).model
        ids = [i for i in range(model.nbody) if model.body(i).name.startswith(ELEMENT_PREFIX)]
        return np.abs(model.body_pos[ids]).max()

    normal = extent("normal")
    for size in SIZES:
        assert extent(size) == pytest.approx(normal * SIZE_SCALE[size], rel=1e-9)
    geo = SHELL_GEOMETRY[shape]
    assert normal == pytest.approx(geo.spacing * (max(geo.count) - 1) / 2, rel=1e-9)


@pytest.mark.parametrize("scale", [SCALE_RANGE[0], 0.97, 1.0371, SCALE_RANGE[1]])
def test_a_float_scale_scales_the_object_and_a_name_shares_its_scene(scale):
    def extent(size):
        model = build_scene("box", size).model
        ids = [i for i in range(model.nbody) if model.body(i).name.startswith(ELEMENT_PREFIX)]
        return np.abs(model.body_pos[ids]).max(), model.geom_size[model.body_geomadr[ids[0]], 0]

    (e1, r1), (e, r) = extent(1.0), extent(scale)
    assert e == pytest.approx(e1 * scale, rel=1e-9) and r == pytest.approx(r1 * scale, rel=1e-9)
    assert build_scene("box", "big") is build_scene("box", 1.08)
    assert build_scene("box", "big").scale == 1.08


@pytest.mark.parametrize(
    "bad, match",
    [
        (0.0, "> 0"),
        (-1.0, "> 0"),
        (float("nan"), "finite"),
        (float("inf"), "finite"),
        (SCALE_RANGE[1] + 0.01, "outside the simulated range"),
        (SCALE_RANGE[0] - 0.01, "outside the simulated range"),
        (True, "must be a number"),
        (None, "must be a number"),
    ],
)
def test_bad_scales_are_refused_with_the_value_and_the_range(bad, match):
    with pytest.raises(ValueError, match=match):
        check_scale(bad)
    with pytest.raises(ValueError, match=match):
        build_scene("box", bad)
    with pytest.raises(ValueError, match=match):
        EpisodeSpec("box", bad, 10.0, Pose(), 0)


def test_stiffness_is_set_without_recompiling():
    scene = build_scene("sphere")
    model = episode_model(scene, 42.0, Pose())
    ids = object_joint_ids(model)
    assert np.all(model.jnt_stiffness[ids] == 42.0)
    assert np.all(model.tendon_stiffness == 42.0)
    # The cached scene itself is untouched.
    assert not np.any(scene.model.jnt_stiffness[ids] == 42.0)


def test_pose_moves_the_object_body():
    scene = build_scene("box")
    model = episode_model(scene, 10.0, Pose(dpos=(0.004, -0.002, 0.001), rotvec=(0.0, 0.0, 0.05)))
    np.testing.assert_allclose(model.body_pos[scene.object_body] - scene.base_pos, [0.004, -0.002, 0.001])
    # Composing a 0.05 rad yaw with the nominal yaw.
    expected = np.zeros(4)
    mujoco.mju_euler2Quat(expected, np.array([0.0, 0.0, -0.5 + 0.05]), "xyz")
    np.testing.assert_allclose(model.body_quat[scene.object_body], expected, atol=1e-12)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), -float("inf")])
def test_non_positive_or_non_finite_stiffness_is_refused(bad):
    with pytest.raises(ValueError, match="stiffness"):
        check_stiffness(bad)
    with pytest.raises(ValueError, match="> 0 N/m"):
        episode_model(build_scene("box"), bad)


def test_unknown_names_are_refused_with_the_allowed_values():
    with pytest.raises(ValueError, match=r"unknown shape 'cube'.*cylinder"):
        build_scene("cube")
    with pytest.raises(ValueError, match=r"unknown size 'huge'.*small"):
        build_scene("box", "huge")
    with pytest.raises(ValueError, match=r"unknown object model 'foam'.*shell"):
        get_object_model("foam")


@pytest.mark.parametrize("shape", SHAPES)
def test_all_four_fingertips_touch_the_object_while_closing(shape):
    model, data = grasp_state(shape, 50.0, t=1.6)
    obj_geoms = {i for i in range(model.ngeom) if model.geom(i).name.startswith(("obj_",))}
    touching = set()
    for c in data.contact[: data.ncon]:
        for tip_side, obj_side in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
            name = model.geom(tip_side).name
            if name.endswith("_tip_geom") and obj_side in obj_geoms:
                touching.add(name.split("_")[0])
    assert touching == {"ff", "mf", "rf", "th"}
