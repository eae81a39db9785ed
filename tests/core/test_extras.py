"""Optional packages are extras: one line naming the extra when one is missing."""

import pytest

from gkin.core import extras


def test_a_missing_package_names_its_extra():
    with pytest.raises(extras.MissingExtra) as e:
        extras.need("gkin_no_such_package.sub", "export", "this command")
    assert str(e.value) == "this command needs gkin_no_such_package, which is not installed: pip install 'gkin[export]'"
    assert isinstance(e.value, ImportError)


def test_an_installed_package_is_returned_and_an_unknown_extra_refused():
    import json

    assert extras.need("json", "xarray", "x") is json
    with pytest.raises(ValueError, match="extra = 'gpu': must be one of export, hpc, s3, xarray"):
        extras.need("json", "gpu", "x")


def test_every_extra_is_an_extra_of_the_package():
    """EXTRAS and pyproject.toml's optional dependencies name the same extras."""
    import tomllib
    from pathlib import Path

    project = tomllib.loads((Path(__file__).resolve().parents[2] / "pyproject.toml").read_text())["project"]
    assert set(extras.EXTRAS) <= set(project["optional-dependencies"])
    deps = " ".join(project["dependencies"])
    for packages in extras.EXTRAS.values():
        for p in packages:
            assert p.replace("_", "-") not in deps, f"{p} is an extra, not a dependency"
