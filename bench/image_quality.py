"""Render time and image quality of Mitsuba's samplers at several spp, against a high-spp reference.

For each model: the 8 input views ``datagen render`` would draw for it (seed 0)
are rendered with the package's scene (path tracer, ambient light plus
headlight, box filter) once at ``--ref-spp`` with the independent sampler (the
reference), then with each sampler and spp. Quality is the PSNR of the stored
8-bit sRGB images over the reference's object pixels; time is the median of
``--repeat`` renders of the 8 views in one scene (set-up excluded, the same
for every sampler).

The candidate ``--choose SAMPLER:SPP`` must reach, on every model, the PSNR of
the baseline ``--baseline SAMPLER:SPP`` (the previous default, independent at
64 spp); ``ratio=`` is the largest over the models of its render time over the
baseline's, measured in the same run (target at most 0.35).

    python bench/image_quality.py
    python bench/image_quality.py --model procedural/chair/0 tests/corpus/formats/CesiumMilkTruck.glb --repeat 5
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from common import camera
from datagen.build import mesh_for_ref, parse_model_spec
from datagen.mitsuba import SAMPLERS, MitsubaScene, sampler_spp, select_variant
from datagen.render import model_seed

DEFAULT_MODELS = [
    "procedural/chair/0",
    "procedural/lamp/0",
    "tests/corpus/geometry/penguin_zup.obj",
    "tests/corpus/ShapeNetCore.v2/04256520/7dfa004c8000b7cfef150cef9f9625f8/models/model_normalized.obj",
    "tests/corpus/formats/CesiumMilkTruck.glb",
]


def psnr(img: np.ndarray, ref: np.ndarray, mask: np.ndarray) -> float:
    """PSNR (dB) of uint8 images over the pixels of ``mask``."""
    d = (img.astype(np.float64) - ref.astype(np.float64))[mask]
    mse = float(np.mean(d * d)) if d.size else 0.0
    return float("inf") if mse == 0 else 10.0 * np.log10(255.0**2 / mse)


def parse_choice(text: str) -> tuple[str, int]:
    name, _, spp = text.partition(":")
    if name not in SAMPLERS or not spp.isdigit() or int(spp) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected SAMPLER:SPP with SAMPLER in {SAMPLERS}")
    if sampler_spp(name, int(spp)) != int(spp):
        raise argparse.ArgumentTypeError(f"{text!r}: {name} renders {sampler_spp(name, int(spp))} samples per pixel")
    return name, int(spp)


def measure(model: str, args, candidates: list[tuple[str, int]]) -> dict:
    """{(sampler, spp): (median seconds, PSNR)} of one model; prints one line per candidate."""
    mesh = mesh_for_ref(parse_model_spec(model))
    ss = np.random.SeedSequence(model_seed(0, model))
    s_views, _, _, s_render = (int(s.generate_state(1)[0]) for s in ss.spawn(4))
    E = camera.random_views(8, s_views)
    seed = s_render % (2**31)
    with MitsubaScene(mesh, resolution=args.res, sampler="independent") as scene:
        ref, ref_mask = scene.render_rgb(E, spp=args.ref_spp, seed=seed + 1)  # another seed than the candidates
    out = {}
    for sampler in sorted({s for s, _ in candidates}):
        with MitsubaScene(mesh, resolution=args.res, sampler=sampler) as scene:
            for s, spp in candidates:
                if s != sampler:
                    continue
                times = []
                for r in range(args.repeat + 1):  # the first render compiles
                    t = time.perf_counter()
                    rgb, _ = scene.render_rgb(E, spp=spp, seed=seed)
                    if r:
                        times.append(time.perf_counter() - t)
                out[(s, spp)] = (float(np.median(times)), psnr(rgb, ref, ref_mask))
    print(f"{model}: reference {args.ref_spp} spp independent, {int(ref_mask.sum())} object pixels in 8 views")
    for (s, spp), (t, q) in sorted(out.items(), key=lambda kv: (kv[0][0], kv[0][1])):
        print(f"  {s:12s} {spp:4d} spp  {t:6.3f} s  {q:6.2f} dB")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", nargs="+", default=DEFAULT_MODELS)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--ref-spp", type=int, default=1024)
    ap.add_argument("--samplers", nargs="+", default=list(SAMPLERS), choices=SAMPLERS)
    ap.add_argument("--spp", nargs="+", type=int, default=[9, 12, 16, 20, 25, 36],
                    help="sample counts to try (each sampler tries those it renders without rounding)")
    ap.add_argument("--baseline", type=parse_choice, default=("independent", 64))
    ap.add_argument("--choose", type=parse_choice, default=("multijitter", 16))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"variant {select_variant()}, 8 views at {args.res} x {args.res}")
    candidates = sorted({(s, n) for s in args.samplers for n in args.spp if sampler_spp(s, n) == n}
                        | {args.baseline, args.choose})
    ratios, ok = [], True
    for m in args.model:
        res = measure(m, args, candidates)
        (tb, qb), (tc, qc) = res[args.baseline], res[args.choose]
        ratios.append(tc / tb)
        ok &= qc >= qb
        print(f"  {args.choose[0]}:{args.choose[1]} against {args.baseline[0]}:{args.baseline[1]}: "
              f"time ratio {tc / tb:.3f}, PSNR {qc:.2f} against {qb:.2f} dB ({'at least' if qc >= qb else 'BELOW'})",
              flush=True)
    print(f"{args.choose[0]}:{args.choose[1]} reaches the baseline's PSNR on every model: {'yes' if ok else 'NO'}")
    print(f"ratio={max(ratios):.3f}")


if __name__ == "__main__":
    main()
