"""docs/ARCHITECTURE.md against the code: its module map names every module, and the import rules
it states hold (checked on every import statement, those inside functions included)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("common", "datagen", "recon", "pipelines")
DOC = ROOT / "docs" / "ARCHITECTURE.md"


def _modules(package: str) -> list[Path]:
    """Every module of ``package`` but its ``__init__.py`` files, relative to the package folder."""
    base = ROOT / package
    return sorted(p.relative_to(base) for p in base.rglob("*.py") if p.name != "__init__.py")


def _sections() -> dict[str, list[str]]:
    """The table rows of each ``## <package>`` section of the map."""
    rows: dict[str, list[str]] = {}
    current = None
    for line in DOC.read_text(encoding="utf-8").splitlines():
        m = re.match(r"## (\w+)\b", line)
        if m:
            current = m.group(1) if m.group(1) in PACKAGES else None
        elif current and line.startswith("|"):
            rows.setdefault(current, []).append(line)
    return rows


def _named(module: Path, rows: list[str]) -> bool:
    """Named by a row whose first cell names the module (``x.py``, ``sub/x.py``) or its folder
    (``sub/``) while the row names the file (``x.py``) in backticks."""
    for row in rows:
        first = row.split("|")[1]
        ticks = re.findall(r"`([^`]+)`", row)
        first_ticks = re.findall(r"`([^`]+)`", first)
        if str(module) in first_ticks or any(str(module) in t.split(", ") for t in first_ticks):
            return True
        folder = str(module.parent) + "/"
        if module.parent != Path(".") and folder in first_ticks and any(
                module.name in re.split(r"[ ,()]+", t) for t in ticks):
            return True
    return False


@pytest.mark.parametrize("package", PACKAGES)
def test_module_map_names_every_module(package):
    rows = _sections().get(package)
    assert rows, f"docs/ARCHITECTURE.md has no '## {package}' section with a table"
    missing = [str(m) for m in _modules(package) if not _named(m, rows)]
    assert not missing, f"docs/ARCHITECTURE.md's {package} map does not name: {missing}"


def test_module_map_names_no_missing_module():
    rows = _sections()
    for package, lines in rows.items():
        for row in lines:
            first = row.split("|")[1]
            for tick in re.findall(r"`([^`]+)`", first):
                for name in tick.split(", "):
                    if name.endswith(".py") or name.endswith("/"):
                        assert (ROOT / package / name).exists(), f"ARCHITECTURE names {package}/{name}, which is absent"


def _imports(path: Path) -> list[str]:
    """Absolute names of every module ``path`` imports (relative imports resolved)."""
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    pkg = parts[:-1] if parts[-1] != "__init__" else parts[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = pkg[: len(pkg) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            out.append(mod)
            out += [f"{mod}.{a.name}" for a in node.names]
    return out


def _all_imports(package: str):
    for path in sorted((ROOT / package).rglob("*.py")):
        for name in _imports(path):
            yield path.relative_to(ROOT), name


def _top(name: str) -> str:
    return name.split(".")[0]


def test_common_imports_no_stage():
    bad = [(str(p), n) for p, n in _all_imports("common") if _top(n) in ("datagen", "recon", "pipelines")]
    assert not bad, f"common imports a stage: {bad}"


def test_datagen_never_imports_torch_recon_or_pipelines():
    bad = [(str(p), n) for p, n in _all_imports("datagen") if _top(n) in ("torch", "recon", "pipelines")]
    assert not bad, bad


#: What recon may import from datagen: the shard folder's reader and schema, and Pix3D photographs
#: as input views (``recon predict --pix3d``).
RECON_MAY_IMPORT = ("datagen.shards", "datagen.sources.pix3d_photos")


def test_recon_imports_only_datagen_interfaces_and_never_mitsuba():
    bad = []
    for p, n in _all_imports("recon"):
        if _top(n) in ("mitsuba", "drjit", "pipelines"):
            bad.append((str(p), n))
        elif _top(n) == "datagen" and n not in ("datagen", "datagen.sources") and not any(
                n == allowed or n.startswith(allowed + ".") for allowed in RECON_MAY_IMPORT):
            bad.append((str(p), n))
    assert not bad, f"recon imports outside its allowed datagen interfaces: {bad}"


def test_rules_stated_in_the_map():
    text = DOC.read_text(encoding="utf-8")
    for allowed in RECON_MAY_IMPORT:
        assert f"`{allowed}`" in text, f"ARCHITECTURE.md does not state that recon may import {allowed}"
