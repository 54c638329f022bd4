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
