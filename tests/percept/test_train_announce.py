"""A long training run says what it will do and about how long before its first epoch."""

import sim.progress
from percept.train import train
from tests.percept.test_train import _cfg, _synthetic


def test_training_announces_its_epochs_and_estimate_when_long(tmp_path, monkeypatch, capsys):
    data = _synthetic()
    train(data, _cfg(epochs=2), tmp_path / "short", device="cpu")
    assert "epochs (nll loss)" not in capsys.readouterr().err  # well under a minute: the bar only
    monkeypatch.setattr(sim.progress, "LONG_WORK_S", 0.0)
    train(data, _cfg(epochs=2), tmp_path / "long", device="cpu")
    err = capsys.readouterr().err
    assert "training 2 epochs (nll loss) on 17 episodes, validating on 7, on cpu: about 0 s" in err
    assert "5 ms per training episode and epoch, measured on 2 CPU cores" in err and "--resume continues" in err
