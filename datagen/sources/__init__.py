"""Model sources: what a dataset is built from, as a sorted list of :class:`ModelRef`.

Sources
    * ShapeNetCore v1 (``<root>/<synset>/<id>/model.obj``) and v2
      (``<root>/<synset>/<id>/models/model_normalized.obj``, textures in
      ``<root>/<synset>/<id>/images/``, referenced as ``../images/...`` from the
      MTL), detected per model, with or without ``taxonomy.json``:
      :func:`list_shapenet`.
    * A folder of meshes (obj, ply, off, glb, gltf, stl), the category taken from
      each file's parent folder or fixed: :func:`list_folder`; one mesh file on its
      own (ShapeNetCore and ModelNet layouts recognised): :func:`model_ref_for_file`.
    * The procedural shape library (``datagen.procedural.make_shape(category,
      index, seed)``); only references are listed here: :func:`list_procedural`.
    * Pix3D (``pix3d.json``), one reference per real image: :func:`list_pix3d`.

Every listing applies the split rule (:mod:`.splits`: a model's split depends on its
key alone) and the denylist (:mod:`.denylist`). The catalogue (``data_manifest.yaml``)
names the datasets that can be built; :func:`resolve_source` turns one of its entries
into its model references.

Modules:

* ``refs``: :class:`ModelRef`, :func:`make_extra`, :class:`SourceError`;
* ``splits``: :func:`split_value`, :func:`split_of` (the hash rule; by rank for
  procedural categories), :func:`load_split_file` (overrides);
* ``denylist``: :data:`BUILTIN_DENYLIST`, :func:`load_denylist`, :func:`resolve_denylist`;
* one module per source: ``shapenet`` (also the category tables: :data:`SHAPENET_SEEN`,
  :data:`SHAPENET_UNSEEN`, :data:`SYNSET_NAMES`, :data:`CATEGORY_ALIASES`,
  :data:`PAPER_CATEGORIES`), ``folder`` (folders and single files), ``procedural``,
  ``pix3d`` (the listing, and the poses of its records);
* ``pix3d_photos``: Pix3D photographs as input views (:func:`~.pix3d_photos.prepare_photo`,
  :func:`~.pix3d_photos.photo_row`; imported from there, not re-exported here);
* ``catalogue``: :func:`load_catalogue`, :func:`validate_entry`, :func:`catalogue_entry`,
  :func:`resolve_source`, :func:`apply_limit`, :func:`summarise`.

This package needs neither torch nor Mitsuba.
"""

from __future__ import annotations

from .catalogue import (RENDER_KEYS, SOURCE_TYPES, CatalogueError, apply_limit, catalogue_entry, load_catalogue,
                        resolve_source, summarise, validate_entry)
from .denylist import BUILTIN_DENYLIST, load_denylist, resolve_denylist
from .folder import MESH_EXTENSIONS, list_folder, model_ref_for_file
from .pix3d import PIX3D_SEEN, PIX3D_UNSEEN, list_pix3d
from .procedural import list_procedural
from .refs import SPLITS, ModelRef, SourceError, make_extra
from .shapenet import (CATEGORY_ALIASES, PAPER_CATEGORIES, SHAPENET_SEEN, SHAPENET_UNSEEN, SYNSET_NAMES,
                       list_shapenet, read_taxonomy, shapenet_model_dir, shapenet_synset, synset_name)
from .splits import load_split_file, split_of, split_value

__all__ = [
    "BUILTIN_DENYLIST", "CATEGORY_ALIASES", "CatalogueError", "MESH_EXTENSIONS", "ModelRef",
    "PAPER_CATEGORIES", "PIX3D_SEEN", "PIX3D_UNSEEN", "RENDER_KEYS", "SHAPENET_SEEN", "SHAPENET_UNSEEN",
    "SOURCE_TYPES", "SPLITS", "SYNSET_NAMES", "SourceError", "apply_limit", "catalogue_entry", "list_folder",
    "list_pix3d", "list_procedural", "list_shapenet", "load_catalogue", "load_denylist",
    "load_split_file", "make_extra", "model_ref_for_file", "read_taxonomy", "resolve_denylist", "resolve_source",
    "shapenet_model_dir",
    "shapenet_synset", "split_of", "split_value", "summarise", "synset_name", "validate_entry",
]
