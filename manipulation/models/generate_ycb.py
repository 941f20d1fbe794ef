"""Writes the six YCB object models: textured OBJ meshes, MTL files, PNG
textures and SDFs.

    python -m manipulation.models.generate_ycb            # into manipulation/models/ycb
    python -m manipulation.models.generate_ycb --out DIR  # anywhere else

The output is deterministic: running it twice gives byte-identical files.
Sizes and masses come from ``manipulation.models.YCB_OBJECTS`` (the published
YCB values, docs/facts.md 3a); no scanned YCB data is used. Each object is one
link whose origin is the centre of its bounding box, +y toward the object's
bottom and +z out of the front label. The parts: ``ycb_shapes`` (each object's
shape and label art), ``ycb_canvas`` and ``ycb_png`` (the textures and their
deterministic PNG encoding), ``ycb_mesh`` (OBJ and MTL) and ``ycb_sdf`` (the
SDF, with inertia and collision).
"""

import argparse
import os

from manipulation.models import YCB_OBJECTS, models_dir
from manipulation.models.ycb_mesh import mtl
from manipulation.models.ycb_png import encode_png
from manipulation.models.ycb_sdf import sdf
from manipulation.models.ycb_shapes import build

__all__ = ["encode_png", "generate", "main"]  # encode_png: the textures' PNG writer


def generate(out_dir=None):
    """Writes every YCB file under ``out_dir`` (default: this package's
    ``ycb`` directory): ``<name>.sdf`` and ``meshes/<name>.{obj,mtl,png}``.
    Returns the written paths, relative to ``out_dir``."""
    if out_dir is None:
        out_dir = os.path.join(models_dir(), "ycb")
    os.makedirs(os.path.join(out_dir, "meshes"), exist_ok=True)
    written = []

    def put(rel, data):
        path = os.path.join(out_dir, rel)
        if isinstance(data, str):
            data = data.encode("utf-8")
        with open(path, "wb") as f:
            f.write(data)
        written.append(rel)

    for name, info in YCB_OBJECTS.items():
        mesh, canvas, collision, corners = build(name, info)
        material = name
        put(os.path.join("meshes", f"{name}.png"), canvas.png())
        put(os.path.join("meshes", f"{name}.mtl"), mtl(material, f"{name}.png"))
        put(os.path.join("meshes", f"{name}.obj"), mesh.obj(f"{name}.mtl", material))
        put(f"{name}.sdf", sdf(name, info, collision, corners))
    return written


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--out", default=None, help="output directory (default: manipulation/models/ycb)"
    )
    args = parser.parse_args(argv)
    for rel in generate(args.out):
        print(rel)


if __name__ == "__main__":
    main()
