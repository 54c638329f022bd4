import numpy as np
import pytest

from sim.constants import EPISODE_STEPS, FLEXION_JOINTS
from sim.profiles import TABLE1, CommandProfile, Phase, get_profile


def test_table1_phases_follow_the_authors_scripts():
    cmd = TABLE1.commands()
    assert cmd.shape == (EPISODE_STEPS, len(FLEXION_JOINTS))
    j1, th3 = FLEXION_JOINTS.index("ffj1"), FLEXION_JOINTS.index("thj3")
    assert np.all(cmd[:200] == 0.0)
    assert np.all(cmd[200:400, j1] == 0.175) and np.all(cmd[200:400, th3] == 0.05)
    t = np.arange(400, 1800) * 1e-3
    np.testing.assert_allclose(cmd[400:1800, j1], 0.84 * np.sin(t - 0.2))
    np.testing.assert_allclose(cmd[400:1800, th3], 0.24 * np.sin(t - 0.2))
    assert np.all(cmd[1800:] == 0.0)


def test_profiles_are_declared_as_data():
    ramp = CommandProfile("probe", (Phase(0.0, 0.1, "hold", {"ffj1": 0.3}),), steps=200)
    cmd = ramp.commands()
    assert np.all(cmd[:100, 0] == 0.3) and np.all(cmd[100:] == 0.0) and np.all(cmd[:, 1:] == 0.0)


def test_bad_profiles_are_refused():
    with pytest.raises(ValueError, match="unknown joints"):
        Phase(0.0, 1.0, "hold", {"ffj9": 1.0})
    with pytest.raises(ValueError, match="kind"):
        Phase(0.0, 1.0, "ramp")
    with pytest.raises(ValueError, match="must exceed"):
        Phase(1.0, 1.0)
    with pytest.raises(ValueError, match="unknown profile"):
        get_profile("nope")


def test_the_registry_holds_table1_and_the_stair_probe():
    from sim.profiles import PROFILES, SQUEEZE, SQUEEZE_LEVEL, SQUEEZE_TOP, STAIR, STAIR_HIGH, STAIR_LOW

    assert (
        list(PROFILES) == ["table1", "stair", "squeeze", "press", "quickstair", "tap", "easeoff"]
        and PROFILES["stair"] is STAIR
    )
    assert all(get_profile(name).name == name for name in PROFILES)
    cmd = STAIR.commands()
    j1 = FLEXION_JOINTS.index("ffj1")
    # Pre-touch as Table 1, then two held levels of its closing amplitude (0.84 rad on ffj1).
    np.testing.assert_array_equal(cmd[:400], TABLE1.commands()[:400])
    np.testing.assert_allclose(cmd[400:1300, j1], STAIR_LOW * 0.84)
    np.testing.assert_allclose(cmd[1300:, j1], STAIR_HIGH * 0.84)
    assert STAIR.duration == pytest.approx(2.2) and STAIR.sense_window == (0.4, 2.2)
    assert TABLE1.sense_window == (0.4, 1.8)
    # The squeeze starts where Table 1's closing starts, rises monotonically and holds 1.4 A.
    sq = SQUEEZE.commands()[:, j1]
    assert sq[400] == pytest.approx(TABLE1.commands()[400, j1], abs=1e-9)
    top = round(SQUEEZE_TOP * 1000)
    assert np.all(np.diff(sq[400:top]) > 0)
    np.testing.assert_allclose(sq[top:], SQUEEZE_LEVEL * 0.84)


def test_the_press_is_the_stairs_first_level_alone():
    from sim.profiles import PRESS, STAIR

    # The same commands as stair until its step up, where the shorter episode ends: one press
    # of the 1.3 s costs 1.3 / 2.2 of a Table 1 probe.
    assert PRESS.steps == 1300 and PRESS.duration == pytest.approx(1.3)
    np.testing.assert_array_equal(PRESS.commands(), STAIR.commands()[:1300])
    assert PRESS.sense_window == (0.4, 1.3)
    assert PRESS.fingerprint() != STAIR.fingerprint()


def test_the_quick_stair_holds_stairs_two_levels_for_half_as_long():
    from sim.profiles import QUICKSTAIR, STAIR, STAIR_HIGH, STAIR_LOW

    cmd, j1 = QUICKSTAIR.commands(), FLEXION_JOINTS.index("ffj1")
    assert QUICKSTAIR.steps == 1300 and QUICKSTAIR.sense_window == (0.4, 1.3)
    np.testing.assert_array_equal(cmd[:850], STAIR.commands()[:850])  # the same until its step up
    np.testing.assert_allclose(cmd[400:850, j1], STAIR_LOW * 0.84)
    np.testing.assert_allclose(cmd[850:, j1], STAIR_HIGH * 0.84)


def test_the_tap_holds_stairs_two_levels_for_0_2_s_each():
    from sim.profiles import QUICKSTAIR, STAIR_HIGH, STAIR_LOW, TAP

    cmd, j1 = TAP.commands(), FLEXION_JOINTS.index("ffj1")
    # 0.8 s in all: a tap costs 0.8 / 2.2 of a Table 1 probe.
    assert TAP.steps == 800 and TAP.duration == pytest.approx(0.8) and TAP.sense_window == (0.4, 0.8)
    np.testing.assert_array_equal(cmd[:600], QUICKSTAIR.commands()[:600])  # the same until its step up
    np.testing.assert_allclose(cmd[400:600, j1], STAIR_LOW * 0.84)
    np.testing.assert_allclose(cmd[600:, j1], STAIR_HIGH * 0.84)
    assert TAP.fingerprint() != QUICKSTAIR.fingerprint()


def test_the_ease_off_holds_quickstairs_levels_in_the_other_order():
    from sim.profiles import EASEOFF, QUICKSTAIR, STAIR_HIGH, STAIR_LOW

    cmd, j1 = EASEOFF.commands(), FLEXION_JOINTS.index("ffj1")
    # As long as quickstair (1.3 s), the same pre-touch, then pressed to 1.2 A and eased to 0.7 A.
    assert EASEOFF.steps == QUICKSTAIR.steps == 1300 and EASEOFF.sense_window == QUICKSTAIR.sense_window
    np.testing.assert_array_equal(cmd[:400], QUICKSTAIR.commands()[:400])
    np.testing.assert_allclose(cmd[400:850, j1], STAIR_HIGH * 0.84)
    np.testing.assert_allclose(cmd[850:, j1], STAIR_LOW * 0.84)
    assert EASEOFF.fingerprint() != QUICKSTAIR.fingerprint()


def test_a_profile_without_a_sense_window_reads_the_whole_episode():
    p = CommandProfile("probe", (Phase(0.0, 0.1, "hold", {}),), steps=300)
    assert p.duration == pytest.approx(0.3) and p.sense_window == (0.0, p.duration)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"name": "a.b"}, "non-empty word"),
        ({"name": ""}, "non-empty word"),
        ({"phases": ()}, "no phases"),
        ({"steps": 0}, "must be positive"),
        ({"sense": (0.5, 0.4)}, "sense window"),
        ({"sense": (0.0, 3.0)}, "sense window"),
    ],
)
def test_bad_profile_definitions_are_refused(kwargs, match):
    base = {"name": "probe", "phases": (Phase(0.0, 0.1, "hold", {}),), "steps": 2200}
    with pytest.raises(ValueError, match=match):
        CommandProfile(**(base | kwargs))
