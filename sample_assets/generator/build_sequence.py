#!/usr/bin/env python
"""Build the sample animation, sample_assets/sequences/ (issue #27), from the sample assets.

    python sample_assets/generator/build_sequence.py [--frames 48]

Writes ``sequences/characters/<name>.usdc`` for every sample character (its stage sublayered,
its four key poses played over the frames) and ``sequences/garments/<garment>.usdc`` for the
animated garments: each modelled on its source character at frame 1, then posed through every
frame by its rig (weights transferred from the body, linear blend skinning). See sequence.py.
Needs the dev venv (refit_pipeline, usd-core); the MakeHuman data is not needed.
"""
from __future__ import annotations

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ASSETS = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(ASSETS))
os.environ.setdefault("PXR_WORK_THREAD_LIMIT", "2")

from characters import CHARACTER_NAMES  # noqa: E402
from sequence import FRAMES, Character, rigged_sequence, write_character_layer, write_garment_sequence  # noqa: E402

# garment, its prim, source character: the skirt whose hem pops between the legs, and a top
# light enough to keep in the repository (48 frames of the 25k-vertex outfit would be 17 MB)
GARMENTS = [("skirt", "/Garment/Skirt", "adult_female"),
            ("tshirt_lowpoly", "/Garment/Tshirt_lowpoly", "adult_male")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=FRAMES)
    args = ap.parse_args(argv)
    from refit_pipeline.usd.mesh import load_mesh  # noqa: PLC0415

    out = os.path.join(ASSETS, "sequences")
    os.makedirs(os.path.join(out, "characters"), exist_ok=True)
    os.makedirs(os.path.join(out, "garments"), exist_ok=True)
    layers = {}
    for name in CHARACTER_NAMES:
        layers[name] = os.path.join(out, "characters", f"{name}.usdc")
        write_character_layer(os.path.join(ASSETS, "characters", f"{name}.usdc"), layers[name], args.frames)
        print("wrote", os.path.relpath(layers[name], ASSETS), flush=True)
    times = [float(f) for f in range(1, args.frames + 1)]
    for garment, prim, source in GARMENTS:
        src = os.path.join(ASSETS, "garments", f"{garment}.usdc")
        mesh = load_mesh(src, prim, 1)[0]
        poses = rigged_sequence([mesh], Character(source, layers[source]), times)
        path = os.path.join(out, "garments", f"{garment}.usdc")
        write_garment_sequence(src, [prim], poses, path)
        print("wrote", os.path.relpath(path, ASSETS), f"({len(times)} frames)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
