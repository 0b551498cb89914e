"""`import optdrive` gives its subpackages as attributes, loaded on first use (PEP 562):
the README's `optdrive.train.TrainedRun.load(...)` after a bare `import optdrive`."""

import importlib

import pytest

import optdrive


@pytest.mark.parametrize("name", sorted(optdrive.SUBPACKAGES))
def test_a_subpackage_is_an_attribute_of_optdrive(name):
    # the hook itself: the test session may have imported the module already
    assert optdrive.__getattr__(name) is importlib.import_module(f"optdrive.{name}")
    assert name in dir(optdrive)


def test_the_readme_names_resolve_and_others_are_an_attribute_error():
    assert optdrive.__getattr__("train").TrainedRun.load
    with pytest.raises(AttributeError, match="no attribute 'trian'"):
        optdrive.__getattr__("trian")
