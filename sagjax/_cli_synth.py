"""`sagjax synth`: write one synthetic scene (photo, record, truth) to a folder.

A thin layer over `sagjax.synth`; no science here.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_parser", "run"]

_KINDS = ("field", "lab", "random")


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the `synth` sub-command; its handler is stored as `func` (= `run`)."""
    p = subparsers.add_parser(
        "synth",
        help="write a synthetic photo with its measurement record and exact truth",
        description=(
            "Render a synthetic scene with known sag and write OUT_FOLDER/NAME.jpg, "
            "NAME.json (the measurement record) and NAME.truth.json. "
            "--kind field/lab picks one of the paper's Table 3 / Table 1-2 geometries "
            "(chosen by --seed); --kind random draws from the broad synthetic set."
        ),
        epilog=(
            "examples:\n"
            "  sagjax synth scenes --kind field --seed 1\n"
            "  sagjax synth scenes --kind lab --seed 12 --name lab12\n"
            "  sagjax synth scenes --kind random --seed 7 --scale 0.5\n"
            "  sagjax measure scenes/field_1.json   # then measure what it wrote\n"
            "(small --scale values make faint, often sub-pixel wires that sagjax may\n"
            "rightly refuse to measure)"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "out_folder", metavar="OUT_FOLDER", help="folder to write into (created if missing)"
    )
    p.add_argument("--kind", choices=_KINDS, default="field", help="scene family (default: field)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--name", default=None, help="file stem (default: <kind>_<seed>)")
    p.add_argument(
        "--scale", type=float, default=1.0, help="image scale, e.g. 0.25 for a fast, small image"
    )
    p.add_argument("--overwrite", action="store_true", help="replace existing files")
    p.set_defaults(func=run)
    return p


def _spec_for(kind: str, seed: int, scale: float):
    import numpy as np

    from . import synth

    if kind == "random":
        spec = synth.random_scene_spec(np.random.default_rng(seed))
        return synth.with_image_scale(spec, scale)
    views = [v for v in synth.paper_table_views(scale) if (v.table == 3) == (kind == "field")]
    return views[seed % len(views)].spec


def run(args: argparse.Namespace) -> int:
    """Render and write the scene; print the record path and the true sag.

    Returns 0 on success, 1 with one line on stderr otherwise (no traceback).
    """
    try:
        from . import synth

        if not args.scale > 0:
            raise ValueError(f"--scale must be > 0, got {args.scale}")
        name = args.name or f"{args.kind}_{args.seed}"
        spec = _spec_for(args.kind, args.seed, args.scale)
        scene = synth.render(spec, seed=args.seed)
        path = synth.write_scene(scene, args.out_folder, name, overwrite=args.overwrite)
    except (OSError, ValueError, RuntimeError) as e:
        print(f"sagjax synth: error: {e}", file=sys.stderr)
        return 1
    print(f"{path}  true sag {scene.truth['sag_m']:.4f} m")
    return 0
