"""Fixtures that every test folder can ask for by name.

The helper modules stay importable as before (``tests.shardfixtures``,
``tests.meshfixtures``, ``tests.sourcefixtures``, ``tests.cliharness``); these
fixtures wrap them where a test only needs the result:

* ``fake_build(**kwargs)``: the folder of :func:`tests.shardfixtures.make_fake_build`
  with those arguments, built once per test session and shared by every test that
  asks for the same arguments. Treat it as read-only; a test that changes a dataset
  builds its own with ``make_fake_build(tmp_path / ...)``.
* ``tiny_demo``: ``python -m pipelines demo --out OUT --size tiny`` run once per session (README's
  main job at its smoke size), shared by ``tests/pipelines/test_demo.py`` and
  ``tests/test_readme_run.py``: its ``out``, ``argv`` (after ``-m pipelines``), ``returncode``,
  ``stdout`` and ``stderr``. Treat its folder as read-only.
"""

from __future__ import annotations

import json
import subprocess
import sys
from types import SimpleNamespace

import pytest

from tests.shardfixtures import make_fake_build


@pytest.fixture(scope="session")
def fake_build(tmp_path_factory):
    """Factory: ``fake_build(n_models=6, views=2, res=32, categories=..., seed=0, splits=None)``
    -> a read-only built dataset folder, made once per distinct set of arguments."""
    made: dict[str, object] = {}

    def get(**kwargs):
        if "categories" in kwargs:
            kwargs["categories"] = list(kwargs["categories"])
        if kwargs.get("splits") is not None:
            kwargs["splits"] = list(kwargs["splits"])
        key = json.dumps(kwargs, sort_keys=True)
        if key not in made:
            made[key] = make_fake_build(tmp_path_factory.mktemp("fake_build") / "data", **kwargs)
        return made[key]

    return get


@pytest.fixture(scope="session")
def tiny_demo(tmp_path_factory):
    """The tiny demo, run once per session (see the module doc)."""
    out = tmp_path_factory.mktemp("demo") / "tiny"
    argv = ["demo", "--out", str(out), "--size", "tiny"]
    r = subprocess.run([sys.executable, "-m", "pipelines", *argv], capture_output=True, text=True, timeout=600)
    return SimpleNamespace(out=out, argv=argv, returncode=r.returncode, stdout=r.stdout, stderr=r.stderr)
