# Provenance of every file in tests/corpus (paths relative to this folder).
# One entry per file or per model folder. Licences are SPDX ids; full texts
# (where a licence asks for them to travel with the files) are in LICENSES/.
# "derived" says what was changed; derivations were done with trimesh 5.2.5,
# fast_simplification 0.2.0 (quadric decimation) and Pillow; textures were
# downscaled to 512x512 JPEG (quality 85). ShapeNet-like model ids are
# md5(label) of the source asset, NOT real ShapeNet ids; no ShapeNet or
# ModelNet file is included anywhere.
# expect: "load" = a loader must accept it (possibly with a warning, e.g. a
# missing MTL or texture, a fused OFF header); "refuse: ..." = genuinely broken.

sources:
  odedstein/meshes: {commit: 835213277571d625722d25880c9c3010c6f45a5a, url: https://github.com/odedstein/meshes}
  RobotLocomotion/models: {commit: 4723170e1c8ee8bc59c342bb5c491ab8f263f1fb, url: https://github.com/RobotLocomotion/models}
  mikedh/trimesh: {commit: a513c0e2cfa6dfbd3121a6dfd8ceb002b9ef55d8, url: https://github.com/mikedh/trimesh}
  alecjacobson/common-3d-test-models: {commit: 8a4f8642acaf43f9cd7b67858a1502e1055ef202, url: https://github.com/alecjacobson/common-3d-test-models}

files:
# ------------------------------------------------------------------ ShapeNetCore.v1 layout
- path: ShapeNetCore.v1/03001627/7ce4ad3f54c19adc7612fd8363a9f013/   # model.obj, model.mtl, images/texture0.jpg
  source: RobotLocomotion/models tutorials/models/assets/painted_wooden_stool_1k.gltf (+ painted_wooden_stool.bin, textures/painted_wooden_stool_diff_1k.jpg); originally Poly Haven https://polyhaven.com/a/painted_wooden_stool
  commit: 4723170e1c8ee8bc59c342bb5c491ab8f263f1fb
  licence: CC0-1.0
  author: Poly Haven (tutorials/LICENSE marks the folder CC0 1.0)
  derived: glTF -> OBJ (positions and UVs, node transforms applied, units metres, y-up as in the source); one material material_0_24 with map_Kd images/texture0.jpg (base-colour texture downscaled 1024->512 JPEG); normal/ARM maps dropped
  covers: [shapenet-v1-layout, synset-chair, textured-obj, thin-parts-legs]
  expect: load
- path: ShapeNetCore.v1/04379243/f680ec0617e7743f4b78e5101a1e3ffe/   # model.obj, model.mtl, images/texture0.jpg
  source: RobotLocomotion/models tutorials/models/assets/wooden_table_02_1k.gltf (+ wooden_table_02.bin, textures/wooden_table_02_diff_1k.jpg); originally Poly Haven https://polyhaven.com/a/wooden_table_02
  commit: 4723170e1c8ee8bc59c342bb5c491ab8f263f1fb
  licence: CC0-1.0
  author: Poly Haven
  derived: same conversion as the chair above (glTF -> OBJ + MTL + images/texture0.jpg 512 px)
  covers: [shapenet-v1-layout, synset-table, textured-obj, thin-parts-legs]
  expect: load

# ------------------------------------------------------------------ ShapeNetCore.v2 layout
- path: ShapeNetCore.v2/02691156/496c23acad58226f2378bd730aa5eb05/   # models/model_normalized.obj + .mtl, no images/
  source: odedstein/meshes objects/plane/plane.obj (remeshed by Oded Stein from Thingiverse thing:182252)
  commit: 835213277571d625722d25880c9c3010c6f45a5a
  licence: CC-BY-3.0
  author: "YahooJAPAN (original, https://www.thingiverse.com/thing:182252); remeshed by Oded Stein (odedstein/meshes). Licence: https://creativecommons.org/licenses/by/3.0/"
  derived: full resolution (17456 triangles; duplicate vertices merged; a quadric decimation to 4000 triangles lost 76% of the surface area, so none is applied); rotated from the source's z-up to y-up; v2 normalisation (bbox centred at origin, bbox diagonal 1); untextured MTL (Kd only, material_0_1_8)
  covers: [shapenet-v2-layout, synset-airplane, thin-parts-wings, untextured-mtl]
  expect: load
- path: ShapeNetCore.v2/04256520/7dfa004c8000b7cfef150cef9f9625f8/   # models/model_normalized.obj + .mtl, images/texture0.jpg
  source: RobotLocomotion/models tutorials/models/assets/sofa_03_1k.gltf (+ sofa_03.bin, textures/sofa_03_diff_1k.jpg); originally Poly Haven https://polyhaven.com/a/sofa_03
  commit: 4723170e1c8ee8bc59c342bb5c491ab8f263f1fb
  licence: CC0-1.0
  author: Poly Haven
  derived: "glTF (2 meshes: sofa body and fringe) -> one OBJ with 2 materials (material_0_24, material_1_24), both map_Kd ../images/texture0.jpg (diffuse downscaled to 512 px); v2 normalisation"
  covers: [shapenet-v2-layout, synset-sofa, v2-texture-in-images-folder, several-materials, thin-parts-fringe]
  expect: load
- path: ShapeNetCore.v2/02880940/ae9b6482e22c9687dce6be682f551d22/   # models/model_normalized.obj only
  source: RobotLocomotion/models dishes/assets/evo_bowl.gltf (+ evo_bowl.bin)
  commit: 4723170e1c8ee8bc59c342bb5c491ab8f263f1fb
  licence: BSD-3-Clause
  author: Copyright 2020 Toyota Research Institute (see LICENSES/BSD-3-Clause_TRI-dishes.txt)
  derived: glTF -> OBJ, v2 normalisation; OBJ says "mtllib model_normalized.mtl" and "usemtl material_0_24" but the MTL file is deliberately absent
  covers: [shapenet-v2-layout, synset-bowl, defect-missing-mtl, thin-parts-rim]
  expect: load   # geometry is fine; the MTL is missing (ShapeNet defect) - load with default colour
- path: ShapeNetCore.v2/02958343/c5c054ce078636c3ecc5ed67816c4f06/   # models/model_normalized.obj + .mtl, images/ absent
  source: mikedh/trimesh models/CesiumMilkTruck.glb (a copy of KhronosGroup glTF-Sample-Models 2.0/CesiumMilkTruck)
  commit: a513c0e2cfa6dfbd3121a6dfd8ceb002b9ef55d8
  licence: CC-BY-4.0
  author: "(c) 2017 Cesium, CC BY 4.0 (glTF-Sample-Assets README: 'CC-BY 4.0 International with Trademark Limitations'; the Cesium logo in the texture is a trademark)"
  derived: GLB -> OBJ (5 primitives incl. both wheel instances, 4 materials truck/glass/window_trim/wheels; Kd from baseColorFactor), v2 normalisation; truck and wheels reference ../images/texture0.jpg but images/ is deliberately absent
  covers: [shapenet-v2-layout, synset-car, defect-missing-texture, several-materials, thin-parts-wheels]
  expect: load   # texture missing (ShapeNet defect) - load with the material colour

# ------------------------------------------------------------------ ModelNet40 layout (OFF, z-up)
- path: ModelNet40/airplane/train/airplane_0001.off
  source: odedstein/meshes objects/plane/plane.obj
  commit: 835213277571d625722d25880c9c3010c6f45a5a
  licence: CC-BY-3.0
  author: "YahooJAPAN (https://www.thingiverse.com/thing:182252); remeshed by Oded Stein. Licence: https://creativecommons.org/licenses/by/3.0/"
  derived: full resolution (17456 triangles; duplicate vertices merged; decimation to 2000 triangles lost 87% of the surface area, so none is applied); written as OFF (standard two-line header); kept in the source's native z-up frame and units
  covers: [modelnet-layout, off, z-up, thin-parts-wings]
  expect: load
- path: ModelNet40/chair/train/chair_0001.off
  source: RobotLocomotion/models tutorials/models/assets/painted_wooden_stool_1k.gltf (Poly Haven painted_wooden_stool)
  commit: 4723170e1c8ee8bc59c342bb5c491ab8f263f1fb
  licence: CC0-1.0
  author: Poly Haven
  derived: geometry only (vertices merged), rotated y-up -> z-up, written as OFF with the first line fused with the counts ("OFF384 676 0"), as in many ModelNet files
  covers: [modelnet-layout, off, defect-off-fused-header, z-up, thin-parts-legs]
  expect: load   # the fused header is a known ModelNet defect a loader should tolerate
- path: ModelNet40/bowl/test/bowl_0065.off
  source: RobotLocomotion/models dishes/assets/evo_bowl.gltf
  commit: 4723170e1c8ee8bc59c342bb5c491ab8f263f1fb
  licence: BSD-3-Clause
  author: Copyright 2020 Toyota Research Institute
  derived: vertices merged, rotated y-up -> z-up, decimated 7910 -> 2500 triangles, OFF (standard header)
  covers: [modelnet-layout, modelnet-test-split, off, z-up, thin-parts-rim]
  expect: load

# ------------------------------------------------------------------ formats
- path: formats/spot_vertex_colors_binary.ply
  source: alecjacobson/common-3d-test-models data/spot.zip (spot/spot_triangulated.obj + spot/spot_texture.png)
  commit: 8a4f8642acaf43f9cd7b67858a1502e1055ef202
  licence: CC0-1.0
  author: Keenan Crane (spot/README.txt - "I hereby release it into the public domain")
  derived: per-vertex RGBA colours sampled from spot_texture.png at each vertex UV; written as binary little-endian PLY (trimesh exporter)
  covers: [ply-binary, ply-vertex-colors]
  expect: load
- path: formats/blub_ascii.ply
  source: odedstein/meshes objects/fish/fish_low_resolution.obj (Blub by Keenan Crane)
  commit: 835213277571d625722d25880c9c3010c6f45a5a
  licence: CC0-1.0
  author: Keenan Crane (public domain; remeshed by Oded Stein, also public domain)
  derived: OBJ -> ascii PLY (geometry only)
  covers: [ply-ascii]
  expect: load
- path: formats/featuretype_binary.stl
  source: mikedh/trimesh models/featuretype.STL
  commit: a513c0e2cfa6dfbd3121a6dfd8ceb002b9ef55d8
  licence: MIT
  author: Michael Dawson-Haggerty (trimesh; LICENSES/MIT_trimesh.txt)
  derived: none
  covers: [stl-binary, cad-part, mm-like-units]
  expect: load
- path: formats/stool_ascii.stl
  source: RobotLocomotion/models tutorials/models/assets/painted_wooden_stool_1k.gltf (Poly Haven)
  commit: 4723170e1c8ee8bc59c342bb5c491ab8f263f1fb
  licence: CC0-1.0
  author: Poly Haven
  derived: glTF -> ascii STL (geometry only)
  covers: [stl-ascii, thin-parts-legs]
  expect: load
- path: formats/CesiumMilkTruck.glb
  source: mikedh/trimesh models/CesiumMilkTruck.glb (copy of KhronosGroup glTF-Sample-Models 2.0/CesiumMilkTruck)
  commit: a513c0e2cfa6dfbd3121a6dfd8ceb002b9ef55d8
  licence: CC-BY-4.0
  author: "(c) 2017 Cesium (CC BY 4.0 with trademark limitations: the Cesium logo is a trademark)"
  derived: none
  covers: [glb, glb-embedded-texture, several-materials, instanced-meshes, thin-parts-wheels]
  expect: load
- path: formats/gltf_table/   # wooden_table_02.gltf, wooden_table_02.bin, wooden_table_02_diff_512.jpg
  source: RobotLocomotion/models tutorials/models/assets/wooden_table_02_1k.gltf, wooden_table_02.bin, textures/wooden_table_02_diff_1k.jpg (Poly Haven wooden_table_02)
  commit: 4723170e1c8ee8bc59c342bb5c491ab8f263f1fb
  licence: CC0-1.0
  author: Poly Haven
  derived: .bin unchanged; .gltf edited to keep only the base-colour texture (normal and ARM textures removed), image uri -> wooden_table_02_diff_512.jpg (downscaled 1024 -> 512)
  covers: [gltf, gltf-separate-bin-and-texture, thin-parts-legs]
  expect: load
- path: formats/gltf_skydio2/   # skydio_2_1000_poly.gltf, skydio_2_1000_poly.bin
  source: RobotLocomotion/models skydio_2/skydio_2_1000_poly.gltf, skydio_2_1000_poly.bin
  commit: 4723170e1c8ee8bc59c342bb5c491ab8f263f1fb
  licence: Apache-2.0
  author: Skydio (contributed by Abe Bachrach), converted to glTF by Toyota Research Institute (LICENSES/Apache-2.0.txt)
  derived: none
  covers: [gltf, gltf-separate-bin, many-parts, thin-parts-propellers, open-shells-propellers, large-units-100s]
  expect: load

# ------------------------------------------------------------------ OBJ variants
- path: obj/multitex/   # table_and_stool.obj, table_and_stool.mtl, wooden_table_02_diff.jpg, painted_wooden_stool_diff.jpg
  source: RobotLocomotion/models tutorials/models/assets/wooden_table_02_1k.gltf and painted_wooden_stool_1k.gltf (+ .bin, diffuse textures) (Poly Haven)
  commit: 4723170e1c8ee8bc59c342bb5c491ab8f263f1fb
  licence: CC0-1.0
  author: Poly Haven
  derived: both models written into one OBJ (stool translated +0.9 m in x), two materials each with its own map_Kd texture (downscaled to 512 px)
  covers: [textured-obj, several-materials, several-textures, thin-parts-legs]
  expect: load
- path: obj/spot_v_xyzrgb.obj
  source: alecjacobson/common-3d-test-models data/spot.zip (spot_triangulated.obj, spot_texture.png)
  commit: 8a4f8642acaf43f9cd7b67858a1502e1055ef202
  licence: CC0-1.0
  author: Keenan Crane
  derived: vertex colours sampled from the texture, written as "v x y z r g b" (floats 0..1); no vt/vn/mtllib
  covers: [obj-vertex-colors]
  expect: load
- path: obj/stool_meshlab_vn_interleaved.obj
  source: RobotLocomotion/models tutorials/models/assets/painted_wooden_stool_1k.gltf (Poly Haven)
  commit: 4723170e1c8ee8bc59c342bb5c491ab8f263f1fb
  licence: CC0-1.0
  author: Poly Haven
  derived: geometry re-written in MeshLab's OBJ style (MeshLab header comments, a "vn" line before every "v" line, faces "f i//i", trailer comments); written by script, not by MeshLab itself
  covers: [obj-meshlab-vn-interleaved, thin-parts-legs]
  expect: load
- path: obj/wingnut_negative_indices.obj
  source: odedstein/meshes objects/wingnut/wingnut.obj
  commit: 835213277571d625722d25880c9c3010c6f45a5a
  licence: CC-BY-4.0
  author: Oded Stein, Eitan Grinspun, Keenan Crane (odedstein/meshes)
  derived: decimated 6090 -> 3000 triangles; faces written with negative (relative) vertex indices
  covers: [obj-negative-indices]
  expect: load
- path: obj/trimesh_negative_indices.obj
  source: mikedh/trimesh models/negative_indices.obj
  commit: a513c0e2cfa6dfbd3121a6dfd8ceb002b9ef55d8
  licence: MIT
  author: Michael Dawson-Haggerty (trimesh)
  derived: none
  covers: [obj-negative-indices, obj-negative-vt-vn-indices, quads]
  expect: load
- path: obj/blub_usemtl_no_mtllib.obj
  source: odedstein/meshes objects/fish/fish_low_resolution.obj (Blub by Keenan Crane)
  commit: 835213277571d625722d25880c9c3010c6f45a5a
  licence: CC0-1.0
  author: Keenan Crane (public domain)
  derived: re-written with "usemtl material_0" and vt lines but no "mtllib" line
  covers: [obj-usemtl-without-mtllib]
  expect: load
- path: obj/spot_control_mesh_quads_pentagons.obj
  source: alecjacobson/common-3d-test-models data/spot.zip (spot/spot_control_mesh.obj)
  commit: 8a4f8642acaf43f9cd7b67858a1502e1055ef202
  licence: CC0-1.0
  author: Keenan Crane
  derived: none (4 triangles, 160 quads, 16 pentagons)
  covers: [quads, polygons]
  expect: load

# ------------------------------------------------------------------ geometry cases
- path: geometry/penguin_zup.obj
  source: odedstein/meshes objects/penguin/penguin.obj
  commit: 835213277571d625722d25880c9c3010c6f45a5a
  licence: CC-BY-4.0
  author: Oded Stein (odedstein/meshes)
  derived: decimated 6720 -> 3000 triangles; rotated +90 deg about x (source y-up -> z-up)
  covers: [z-up]
  expect: load
- path: geometry/penguin_internal_shell.obj
  source: odedstein/meshes objects/penguin/penguin.obj
  commit: 835213277571d625722d25880c9c3010c6f45a5a
  licence: CC-BY-4.0
  author: Oded Stein
  derived: decimated to 2000 triangles; a second copy scaled 0.5 about the bbox centre added inside as object part1 (closed internal surface)
  covers: [internal-faces]
  expect: load
- path: geometry/blub_coplanar_duplicate_faces.obj
  source: odedstein/meshes objects/fish/fish_low_resolution.obj (Blub, Keenan Crane)
  commit: 835213277571d625722d25880c9c3010c6f45a5a
  licence: CC0-1.0
  author: Keenan Crane (public domain)
  derived: "every 4th face duplicated (472 extra faces: half with the same winding, half flipped), same vertices"
  covers: [coplanar-duplicate-faces]
  expect: load
- path: geometry/plane_windows_holes.obj
  source: odedstein/meshes objects/plane/plane_holes.obj
  commit: 835213277571d625722d25880c9c3010c6f45a5a
  licence: CC-BY-3.0
  author: "YahooJAPAN (original, https://www.thingiverse.com/thing:182252); remeshed with cut-out windows by Oded Stein (odedstein/meshes). Licence: https://creativecommons.org/licenses/by/3.0/"
  derived: none
  covers: [holes-see-into-interior, open-shell, thin-parts-wings, z-up]
  expect: load
- path: geometry/boat_open_shell.obj
  source: odedstein/meshes objects/boat/boat.obj
  commit: 835213277571d625722d25880c9c3010c6f45a5a
  licence: CC-BY-4.0
  author: Oded Stein, Eitan Grinspun, Keenan Crane
  derived: decimated 32416 -> 3000 triangles (still an open, single-sheet hull)
  covers: [open-shell, thin-parts-zero-thickness]
  expect: load
- path: geometry/cube_no_bottom_open.obj
  source: odedstein/meshes objects/cube/cube_no_bottom.obj
  commit: 835213277571d625722d25880c9c3010c6f45a5a
  licence: CC-BY-4.0
  author: Oded Stein
  derived: none
  covers: [open-shell, quads-free-triangles]
  expect: load
- path: geometry/spot_tiny_1mm.obj
  source: alecjacobson/common-3d-test-models data/spot.zip (spot_triangulated.obj)
  commit: 8a4f8642acaf43f9cd7b67858a1502e1055ef202
  licence: CC0-1.0
  author: Keenan Crane
  derived: vertices merged, decimated 5856 -> 2000 triangles, scaled so the largest bbox extent is 0.001 (mm-scale in metres); %.9g coordinates
  covers: [tiny-units]
  expect: load
- path: geometry/wingnut_huge_1e4.stl
  source: odedstein/meshes objects/wingnut/wingnut.obj
  commit: 835213277571d625722d25880c9c3010c6f45a5a
  licence: CC-BY-4.0
  author: Oded Stein, Eitan Grinspun, Keenan Crane
  derived: decimated to 2000 triangles, scaled so the largest bbox extent is 1e4; binary STL
  covers: [huge-units, stl-binary, thin-parts-wings]
  expect: load

# ------------------------------------------------------------------ genuinely broken
- path: broken/spot_truncated_binary.ply
  source: alecjacobson/common-3d-test-models data/spot.zip (spot_triangulated.obj)
  commit: 8a4f8642acaf43f9cd7b67858a1502e1055ef202
  licence: CC0-1.0
  author: Keenan Crane
  derived: exported as binary PLY (3225 vertices, 5856 faces declared), then the body cut to its first third (header intact)
  covers: [broken-truncated-binary-ply]
  expect: "refuse: truncated binary PLY (body shorter than the header's element counts)"
- path: broken/blub_faces_past_vertices.obj
  source: odedstein/meshes objects/fish/fish_low_resolution.obj (Blub, Keenan Crane)
  commit: 835213277571d625722d25880c9c3010c6f45a5a
  licence: CC0-1.0
  author: Keenan Crane (public domain)
  derived: "re-written from trimesh's per-corner split of the mesh (5658 vertices), then the last 50 \"v\" lines removed while all faces kept (faces index up to 5658, only 5608 vertices)"
  covers: [broken-face-index-out-of-range]
  expect: "refuse: face indices past the vertex list"
