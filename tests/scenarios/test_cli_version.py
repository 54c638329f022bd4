import tomllib
from importlib.metadata import PackageNotFoundError

import pytest

from scenarios import cli
from scenarios.cli import PYPROJECT, main, package_version


def _pyproject_version():
    with open(PYPROJECT, "rb") as f:
        return tomllib.load(f)["project"]["version"]


def test_version_prints_the_package_version_and_exits_0(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"grasp-belief {package_version()}"


def test_installed_version_matches_pyproject():
    assert package_version() == _pyproject_version()


def test_version_falls_back_to_pyproject_when_not_installed(monkeypatch):
    def missing(name):
        raise PackageNotFoundError(name)

    monkeypatch.setattr("importlib.metadata.version", missing)
    assert cli.package_version() == _pyproject_version()
