"""Every mesh of the real-mesh corpus (tests/corpus, PROVENANCE.yaml) loads, or is refused with a
one-line reason naming the file when PROVENANCE says it is broken (issue 13)."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from datagen.groundtruth.fidelity import corpus_meshes
from datagen.mesh import MeshError, display_path, prepare_mesh
from datagen.sources import SYNSET_NAMES, model_ref_for_file, shapenet_model_dir

CORPUS = Path(__file__).resolve().parents[1] / "corpus"
pytestmark = pytest.mark.skipif(not (CORPUS / "PROVENANCE.yaml").is_file(), reason="tests/corpus is absent")


def _cases():
    if not (CORPUS / "PROVENANCE.yaml").is_file():
        return []
    return [pytest.param(p, expect, id=p.relative_to(CORPUS).as_posix()) for p, expect in corpus_meshes(CORPUS)]


@pytest.mark.parametrize("path, expect", _cases())
def test_corpus_mesh_loads_or_is_refused_for_its_reason(path, expect, caplog):
    ref = model_ref_for_file(path)
    if shapenet_model_dir(path) is not None:  # the ShapeNet-like layouts: synset name, <synset>/<id>
        synset = path.relative_to(CORPUS).parts[1]
        assert ref.category == SYNSET_NAMES[synset] and ref.key.startswith(synset + "/")
    elif path.parent.name in ("train", "test") and path.suffix == ".off":  # the ModelNet layout
        assert ref.category == path.parent.parent.name and ref.split == path.parent.name
    with caplog.at_level(logging.ERROR):
        if expect == "load":
            mesh = prepare_mesh(path, root=ref.root)
            assert mesh.n_faces > 0
        else:
            with pytest.raises(MeshError) as e:
                prepare_mesh(path, root=ref.root)
            msg = str(e.value)
            assert msg.startswith(display_path(path) + ": ") and "\n" not in msg
            assert expect.startswith("refuse")
            words = {"past": "out of range", "truncated": "truncated"}
            assert any(k in expect and v in msg for k, v in words.items()), (expect, msg)
