# Catalogue of the datasets that can be built (`python -m datagen build <name>`).
#
# Read by datagen.sources.load_catalogue (yaml.safe_load: plain YAML only, no
# Python object tags). Each dataset is `defaults` with its own fields on top
# (section by section: an entry's `render:` keys replace only those keys).
# A build writes its own manifest.yaml from the merged entry.
#
# Fields of a dataset:
#   description  what it is for.
#   source       type: procedural | shapenet | folder | pix3d
#                procedural: seed (library seed, make_shape(category, index, seed)),
#                  per_category (int, or mapping category -> int) for seen categories,
#                  per_category_unseen (int) for unseen ones, optional split_models (int: only
#                  the first split_models models of a seen category are split by rank, the
#                  models from that index on are train).
#                shapenet: version (auto | v1 | v2), root (null: given at build time
#                  with --source-root), optional denylist (text file, one key per line)
#                  and split_file (ShapeNet's official split CSV, or key,split).
#                folder: root, extensions, category (null: parent folder name).
#                pix3d: root (folder holding pix3d.json), drop_slightly_occluded (default true:
#                  dropped, as the paper; false keeps them),
#                  margin (around the mask's box, fraction of its longer side, default 0.1),
#                  background (black: composited with the mask, as the renders | keep).
#                Relative paths are relative to this file's folder.
#   categories   seen: trained on; unseen: evaluation only.
#   limit        optional: at most this many models per category (int or mapping),
#                a stable pseudo-random subset (sha256("subset/" + key)).
#   strict_materials  optional, default false: refuse (record as failed) a model
#                whose MTL file or texture image is missing. When false, such a
#                model renders with a default material (the MTL's Kd when only the
#                texture is missing, else grey 0.7) and the manifest lists it under
#                `degraded` with the reason (shard dataset `degraded`).
#   splits       rule: sha256 | fixed-test
#                  sha256: u = int(sha256(key).hexdigest()[:8], 16) / 2**32;
#                    test iff u < test_fraction; val iff test_fraction <= u <
#                    test_fraction + val_fraction; else train. key is
#                    "<synset>/<model_id>" (ShapeNet), the relative path (folder),
#                    "procedural/<category>/<index>" (procedural). The split of a
#                    model depends on its key alone. Procedural categories are
#                    split by rank of u instead: exactly round(n * test_fraction)
#                    test models, at least 1 train and 1 test when n >= 2.
#                  fixed-test: every model is test (Pix3D).
#                unseen: test (all models of unseen categories are test) | sha256.
#   render       the render settings, declared with their meaning, unit and range in
#                datagen/settings.py (RenderConfig; `python -m datagen render --help`
#                lists them): views, resolution, spp, sampler, points, elevation_range,
#                raycast_check, check_stride; the ground-truth settings (GTConfig) in
#                a `gt` mapping, or U and gt_method (its method) at the top level;
#                and the build's shard_size (models per shard) and seed (the build
#                seed). Those marked required there are written in every entry (here
#                in `defaults`, which are RenderConfig's own defaults).

schema_version: 1

defaults:
  splits:
    rule: sha256
    test_fraction: 0.2
    val_fraction: 0.0
    unseen: test
  render:
    views: 8
    resolution: 256
    spp: 16
    sampler: multijitter
    points: 100000
    U: 50
    elevation_range: [-30, 60]
    shard_size: 64
    seed: 0
    gt_method: dense

datasets:
  smoke:
    description: >-
      Tiny procedural set for tests and smoke runs: 2 seen categories x 3 models,
      1 unseen category x 2 test models, 32 x 32, 2 input views.
    source: {type: procedural, seed: 0, per_category: 3, per_category_unseen: 2}
    categories:
      seen: [chair, table]
      unseen: [bed]
    render: {views: 2, resolution: 32, spp: 4, points: 2000, shard_size: 4}

  demo:
    description: >-
      The demo's procedural set: the paper's 13 seen categories x 96 models (90/10
      split by hash rank: 86 train, 10 test each) and its 6 unseen categories x 6
      test models; 64 x 64 images so that the nets train on 2 CPU cores, 4 input
      views, 16 spp, 10,000 stored points. Fixed views by the coverage rule (the
      default), chosen on demo-val. Builds in about 4 minutes on 2 cores.
    source: {type: procedural, seed: 0, per_category: 96, per_category_unseen: 6}
    splits: {test_fraction: 0.1}
    categories:
      seen: [airplane, bench, cabinet, car, chair, display, lamp, loudspeaker, rifle, sofa, table, telephone, vessel]
      unseen: [bed, bookshelf, guitar, laptop, motorcycle, train]
    render: {views: 4, resolution: 64, spp: 16, points: 10000, shard_size: 32}

  demo-val:
    description: >-
      The shapes the demo's settings are chosen on: its 13 seen categories x 10 models
      from another seed of the generator (seed 1: other shapes than the demo's, never
      trained on, not its test split), rendered as the demo's. Evaluate a demo's runs on it
      with recon evaluate --data data/demo-val (README, "The demo's result").
    source: {type: procedural, seed: 1, per_category: 10, per_category_unseen: 0}
    splits: {test_fraction: 1.0}
    categories:
      seen: [airplane, bench, cabinet, car, chair, display, lamp, loudspeaker, rifle, sofa, table, telephone, vessel]
    render: {views: 4, resolution: 64, spp: 16, points: 10000, shard_size: 32}

  procedural:
    description: >-
      Paper-shaped procedural set: the paper's 13 seen categories x 400 models
      (80/20), its 6 unseen categories x 80 test models; 256 x 256, 8 input views.
    source: {type: procedural, seed: 0, per_category: 400, per_category_unseen: 80}
    categories:
      seen: [airplane, bench, cabinet, car, chair, display, lamp, loudspeaker, rifle, sofa, table, telephone, vessel]
      unseen: [bed, bookshelf, guitar, laptop, motorcycle, train]

  shapenet13:
    description: >-
      The paper's multi-category experiment: ShapeNetCore (v1 or v2) 13 categories,
      80/20 train/test split by the sha256 rule. Root given with --source-root.
    source: {type: shapenet, version: auto, root: null}
    categories:
      seen: [airplane, bench, cabinet, car, chair, display, lamp, loudspeaker, rifle, sofa, table, telephone, vessel]

  shapenet-chair:
    description: >-
      The paper's single-category experiment: ShapeNetCore chairs (03001627),
      80/20 split by the sha256 rule. Root given with --source-root.
    source: {type: shapenet, version: auto, root: null}
    categories:
      seen: [chair]

  shapenet-unseen:
    description: >-
      The paper's 6 unseen ShapeNet categories (bed, bookshelf, guitar, laptop,
      motorcycle, train), every model a test model (never trained on; the paper
      does not say which models it used). Root given with --source-root.
    source: {type: shapenet, version: auto, root: null}
    categories:
      unseen: [bed, bookshelf, guitar, laptop, motorcycle, train]

  pix3d:
    description: >-
      Pix3D real images for evaluation, one row per image with its model;
      truncated, occluded and slightly occluded images dropped (as the paper, following
      3D-LMNet and Pix3D's evaluation: 4476 seen, 1048 unseen images; drop_slightly_occluded:
      false keeps the slightly occluded ones). Seen: chair, sofa, table; unseen: bed, bookcase,
      desk, misc, tool, wardrobe. views: 1 (the real photo is the input, ground
      truth aligned to it from Pix3D's pose); points: 40,000 (the supplementary's
      protocol; points_1024 holds the paper's). Root (holding pix3d.json) via --source-root.
    source: {type: pix3d, root: null, drop_slightly_occluded: true, margin: 0.1, background: black}
    categories:
      seen: [chair, sofa, table]
      unseen: [bed, bookcase, desk, misc, tool, wardrobe]
    splits: {rule: fixed-test}
    render: {views: 1, points: 40000}
