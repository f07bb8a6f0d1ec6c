"""Fixtures shared by the build tests: the tiny test catalogue and one undisturbed build of it."""

import pytest

from datagen.build import build
from datagen.settings import BuildOptions
from tests.datagen.test_build import write_catalogue


@pytest.fixture(scope="module")
def catalogue(tmp_path_factory):
    return write_catalogue(tmp_path_factory.mktemp("cat") / "catalogue.yaml")


@pytest.fixture(scope="module")
def reference(tmp_path_factory, catalogue):
    """The ``tiny`` dataset built once, with one job and nothing disturbing it."""
    out = tmp_path_factory.mktemp("ref") / "tiny"
    build("tiny", out, BuildOptions(catalogue=catalogue, jobs=1, quiet=True))
    return out
