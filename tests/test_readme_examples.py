"""The code examples of README.md ("Reading the shards from your own code") run as written
against a small build at their path, ``data/demo``. Each example is the ```python block after
a ``<!-- readme-example: NAME -->`` line."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
_BLOCK = re.compile(r"<!-- readme-example: ([\w-]+) -->\n```python\n(.*?)\n```", re.S)


def examples() -> dict[str, str]:
    return dict(_BLOCK.findall(README.read_text()))


def test_the_examples_are_there():
    assert {"h5py", "torch"} <= set(examples())


@pytest.mark.parametrize("name", ["h5py", "torch"])
def test_example_runs(name, tmp_path, fake_build):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "demo").symlink_to(fake_build(n_models=6, views=2, res=32))
    script = tmp_path / f"readme_example_{name}.py"  # (not named like a module it imports)
    script.write_text(examples()[name])
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip(), "the example printed nothing"
