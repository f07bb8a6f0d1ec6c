"""All disk I/O of built datasets: shards, manifests, checksums.

A dataset is a folder: ``manifest.yaml`` plus ``shard-NNNNN.h5`` files, one row
per model (schema in docs/DESIGN.md). A shard is written under a unique
temporary name ``<name>.partial-<random>`` (two writers never share one),
flushed, closed and then renamed, so a file with a final name is always
complete. The manifest is plain YAML (``yaml.safe_dump`` of plain data), written
with :func:`common.files.atomic_write` and read with ``yaml.safe_load`` only.

Checksums: besides the whole-file sha256 of the manifest, every shard carries
the attribute ``checksums`` (JSON): a sha256 of every dataset's contents (dtype,
shape and values; strings as UTF-8) and of every other attribute, computed
while it is written. :func:`checksum_problems` recomputes them from an open
shard; :func:`check_once` does so at most once per shard file per process (the
training readers call it lazily, on first use); a shard without them is a problem.

The manifest is one typed model (:mod:`.manifest`: :class:`ModelManifest`,
:class:`Stage2Manifest`), written by :func:`write_manifest` and read by
:func:`read_manifest`, which refuses folders of an earlier :data:`SCHEMA_VERSION` in one
line naming the command that rebuilds them.

Modules:

* ``schema``: :data:`REQUIRED`, :data:`STAGE2_REQUIRED`, :data:`STAGE2_COLUMNS`,
  :data:`COMPRESSION`, :data:`SCHEMA_VERSION`, :data:`STAGE2_SCHEMA_VERSION`, :func:`shard_name`, :class:`ShardError`;
* ``writer``: :func:`write_shard`, :class:`ShardWriter`, :func:`stack_rows`;
* ``reader``: :func:`open_shard`, :func:`read_rows`, :func:`decode_strings`;
* ``checksums``: :func:`sha256_file`, :func:`stored_checksums`, :func:`checksum_problems`,
  :func:`check_once`;
* ``manifest``: :class:`ModelManifest`, :class:`Stage2Manifest`, :class:`ShardEntry`,
  :func:`write_manifest`, :func:`read_manifest`, :func:`make_manifest_model`, :func:`rebuild_command`,
  :func:`load_yaml`, :func:`shard_index`, :func:`leftovers`, :func:`remove_leftovers`;
* ``verify``: :func:`~.verify.verify`, ``python -m datagen verify`` (imported from there,
  not re-exported here).
"""

from __future__ import annotations

from .checksums import check_once, checksum_problems, sha256_file, stored_checksums
from .manifest import (KeyReason, Manifest, ModelManifest, ShardEntry, Stage2Manifest, leftovers, load_yaml,
                       make_manifest_model, read_manifest, rebuild_command, remove_leftovers, shard_index,
                       write_manifest)
from .reader import decode_strings, open_shard, read_rows
from .schema import (CHECKSUMS_ATTR, CHECKSUMS_VERSION, COMPRESSION, LIBVER, MANIFEST, PARTIAL_SUFFIX, REQUIRED,
                     SCHEMA_VERSION, STAGE2_COLUMNS, STAGE2_REQUIRED, STAGE2_SCHEMA_VERSION, STRING_DTYPE, ShardError,
                     shard_name)
from .writer import ShardWriter, stack_rows, write_shard

__all__ = [
    "CHECKSUMS_ATTR", "CHECKSUMS_VERSION", "COMPRESSION", "LIBVER", "MANIFEST", "PARTIAL_SUFFIX", "REQUIRED",
    "SCHEMA_VERSION", "STAGE2_COLUMNS", "STAGE2_REQUIRED", "STAGE2_SCHEMA_VERSION", "STRING_DTYPE", "KeyReason",
    "Manifest", "ModelManifest", "ShardEntry", "ShardError", "ShardWriter", "Stage2Manifest",
    "check_once", "checksum_problems", "decode_strings", "leftovers", "load_yaml", "make_manifest_model",
    "open_shard", "read_manifest", "read_rows", "rebuild_command", "remove_leftovers", "sha256_file",
    "shard_index", "shard_name", "stack_rows", "stored_checksums", "write_manifest", "write_shard",
]
