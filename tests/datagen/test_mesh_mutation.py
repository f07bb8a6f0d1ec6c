"""Seeded mutation test of the mesh loaders: no exception but MeshError, no slow case, no memory blow-up.

Small real files of every supported format (OBJ + MTL + texture, OFF, PLY ascii and
binary with a texture, STL ascii and binary, GLB, glTF + bin; from tests/corpus where
a small one exists, else the fixtures of tests/meshfixtures.py) are mutated: truncated,
bytes flipped, tokens swapped and duplicated, numbers replaced by huge counts. Each
mutated copy goes through :func:`datagen.mesh.load_mesh` in a child process whose
address space is capped (``RLIMIT_AS``), so an allocation over the cap is a
MemoryError there, which fails the test like any exception other than MeshError.

The seed is printed; replay a failure with
``DENSEPC_MUTATION_SEED=<seed> DENSEPC_MUTATIONS=<n> pytest tests/datagen/test_mesh_mutation.py``.
"""

from __future__ import annotations

import json
import os
import random
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CORPUS = ROOT / "tests" / "corpus"
N_CASES = int(os.environ.get("DENSEPC_MUTATIONS", "2400"))
SEED = int(os.environ.get("DENSEPC_MUTATION_SEED", str(random.SystemRandom().randrange(2**31))))
CASE_SECONDS = 3.0
MEMORY_CAP = 3 << 30  # address space of the child process
HUGE = [b"4294967295", b"2147483648", b"999999999999", b"18446744073709551615", b"-1", b"1e308", b"nan"]


def make_seeds(folder: Path) -> list[Path]:
    """The seed files (each in a folder of its own with its sidecars)."""
    import trimesh

    from tests import meshfixtures as mf

    def sub(name):
        d = folder / name
        d.mkdir(parents=True)
        return d

    seeds = [mf.write_textured_obj(sub("obj_mtl"), texture_size=8),
             mf.write_off(sub("off")),
             mf.write_stl(sub("stl_bin")),
             mf.write_textured_glb(sub("glb"), texture_size=8),
             mf.write_textured_gltf(sub("gltf")),
             mf.write_colored_ply(sub("ply_colored"))]
    for binary in (False, True):
        d = sub(f"ply_{'bin' if binary else 'ascii'}")
        (d / "tetra.ply").write_bytes(mf._tetra_ply(binary))
        seeds.append(d / "tetra.ply")
    d = sub("ply_tex")  # a PLY with a TextureFile and per-vertex uv
    mf.write_png(d / "tex.png", mf.quadrant_texture(8))
    tm = trimesh.Trimesh(mf.TETRA_VERTICES, mf.TETRA_FACES, process=False)
    head = ["ply", "format ascii 1.0", "comment TextureFile tex.png", "element vertex 4",
            "property float x", "property float y", "property float z", "property float s", "property float t",
            "element face 4", "property list uchar int vertex_indices", "end_header"]
    body = [f"{x} {y} {z} {x} {y}" for x, y, z in tm.vertices] + [f"3 {a} {b} {c}" for a, b, c in tm.faces]
    (d / "tetra.ply").write_text("\n".join(head + body) + "\n")
    seeds.append(d / "tetra.ply")
    d = sub("stl_ascii")
    (d / "tetra.stl").write_bytes(tm.export(file_type="stl_ascii").encode())
    seeds.append(d / "tetra.stl")
    for rel in ("obj/trimesh_negative_indices.obj", "geometry/cube_no_bottom_open.obj"):
        src = CORPUS / rel
        if src.is_file():
            d = sub("corpus_" + src.stem)
            shutil.copy(src, d / src.name)
            seeds.append(d / src.name)
    return seeds


def mutate(data: bytes, rng: random.Random) -> tuple[str, bytes]:
    """One random mutation of ``data``: (what was done, mutated bytes)."""
    kind = rng.choice(["truncate", "flip", "swap", "duplicate", "huge", "huge", "delete_line"])
    if kind == "truncate":
        return kind, data[: rng.randrange(len(data))]
    if kind == "flip":
        b = bytearray(data)
        for _ in range(rng.randint(1, 8)):
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        return kind, bytes(b)
    if kind == "delete_line":
        lines = data.split(b"\n")
        del lines[rng.randrange(len(lines))]
        return kind, b"\n".join(lines)
    tokens = [m.span() for m in re.finditer(rb"[^\s\"{}\[\],:]+", data[:200_000])]
    if not tokens:
        return "truncate", data[: len(data) // 2]
    if kind == "huge":  # a number (a count, an index, a length) made huge
        nums = [s for s in tokens if re.fullmatch(rb"-?\d+(\.\d*)?", data[s[0]:s[1]])] or tokens
        a, b = rng.choice(nums)
        if data[:4] == b"glTF" or (data[:80] and data[80:84] and rng.random() < 0.3):
            # binary length fields: a random little-endian u32 somewhere in the first 100 bytes
            pos = rng.randrange(0, max(min(len(data) - 4, 100), 1))
            return "huge_u32", data[:pos] + rng.choice([0xFFFFFFFF, 0x7FFFFFFF, 1 << 24]).to_bytes(4, "little") \
                + data[pos + 4:]
        return kind, data[:a] + rng.choice(HUGE) + data[b:]
    (a1, b1), (a2, b2) = sorted(rng.sample(tokens, 2)) if len(tokens) > 1 else (tokens[0], tokens[0])
    t1, t2 = data[a1:b1], data[a2:b2]
    if kind == "swap" and b1 <= a2:
        return kind, data[:a1] + t2 + data[b1:a2] + t1 + data[b2:]
    return "duplicate", data[:b1] + b" " + t1 + data[b1:]


def run_cases(seed: int, n: int, work: Path) -> dict:
    """The child: mutate and load ``n`` cases; returns failures, slowest case and peak memory."""
    import resource
    import warnings

    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP, MEMORY_CAP))
    warnings.simplefilter("ignore")
    import logging

    logging.disable(logging.WARNING)
    from datagen.mesh import MeshError, load_mesh

    seeds = make_seeds(work / "seeds")
    rng = random.Random(seed)
    failures, slowest, kinds = [], (0.0, ""), {}
    per_format: dict = {}
    for i in range(n):
        src = seeds[i % len(seeds)]
        case = work / "case"
        if case.exists():
            shutil.rmtree(case)
        shutil.copytree(src.parent, case)
        # mutate the mesh file, and now and then its sidecar (MTL, glTF buffer)
        side = [p for p in case.iterdir() if p.suffix in (".mtl", ".bin") and p.name != src.name]
        target = rng.choice(side) if side and rng.random() < 0.2 else case / src.name
        kind, data = mutate(target.read_bytes() or b" ", rng)
        target.write_bytes(data)
        label = f"case {i} ({src.parent.name}, {kind} of {target.name})"
        t0 = time.perf_counter()
        ok = True
        try:
            load_mesh(case / src.name)
        except MeshError:
            ok = False
        except BaseException as e:  # noqa: BLE001 - every other exception is a failure
            import traceback

            where = " <- ".join(f"{Path(fr.filename).name}:{fr.lineno}" for fr in traceback.extract_tb(e.__traceback__)[::-1][:4])
            failures.append(f"{label}: {type(e).__name__}: {' '.join(str(e).split())[:300]} at {where}")
        dt = time.perf_counter() - t0
        kinds[kind] = kinds.get(kind, 0) + 1
        per_format.setdefault(src.parent.name, [0, 0])[0 if ok else 1] += 1
        if dt > slowest[0]:
            slowest = (dt, label)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"failures": failures, "slowest": slowest, "peak_mb": peak_mb, "kinds": kinds,
            "per_format": per_format, "seeds": len(seeds)}


def test_mutated_meshes_raise_only_mesh_error(tmp_path):
    print(f"mutation seed {SEED} ({N_CASES} cases); replay: DENSEPC_MUTATION_SEED={SEED}")
    proc = subprocess.run([sys.executable, __file__, str(SEED), str(N_CASES), str(tmp_path)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    print(f"seed {SEED}: slowest {res['slowest'][0]:.2f} s ({res['slowest'][1]}), peak RSS {res['peak_mb']:.0f} MB, "
          f"mutations {res['kinds']}, loaded/refused per seed file {res['per_format']}")
    assert res["seeds"] >= 11
    assert not res["failures"], f"seed {SEED}: " + "\n".join(res["failures"][:20])
    assert res["slowest"][0] < CASE_SECONDS, f"seed {SEED}: {res['slowest']}"
    # the mutations are not all refused outright: some copies still load (a weak mutation
    # or a tolerant reader), most are refused with MeshError
    loaded = sum(v[0] for v in res["per_format"].values())
    assert 0 < loaded < N_CASES


if __name__ == "__main__":
    seed, n, work = int(sys.argv[1]), int(sys.argv[2]), Path(sys.argv[3])
    print(json.dumps(run_cases(seed, n, work)))
