"""closed-loop --live says how many grasps it may simulate, and for about how long, before the first."""

from scenarios.probes import LIVE_GRASP_S, LiveSource
from tests.scenarios.test_probes import MODEL


def test_a_long_live_run_is_announced_and_a_short_one_is_not(capsys):
    LiveSource("iid", MODEL, n_objects=200)
    err = capsys.readouterr().err
    assert "grasping 200 objects of 'iid' live" in err and "200 to 1000 grasps: about 4 min" in err
    assert f"{LIVE_GRASP_S:g} s per grasp, measured on 2 cores; up to about 22 min" in err and "--bank" in err
    LiveSource("iid", MODEL, n_objects=3)
    assert "grasping" not in capsys.readouterr().err
