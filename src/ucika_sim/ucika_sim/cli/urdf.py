"""``ucika-urdf``: write the URDF of one design (Table 1 by default) to a file, or to stdout with ``-o -``.

Example::

    ucika-urdf -o ucika.urdf
    ucika-urdf --l2 0.2 --L 0.3 --CC 0.08 -o long_tail.urdf
"""

from __future__ import annotations

import argparse
import sys

from ucika_sim.physics.design import DesignError, FixedConstants
from .design_arguments import add_design_arguments, design_from_arguments
from ucika_sim.visual.fish_geometry import DEFAULT_PEDUNCLE_HEIGHT_M, FishGeometry
from ucika_sim.visual.urdf import BODY_MESH_URI, LinkNames, robot_urdf


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ucika-urdf", description="Write the URDF of one UC-Ika 1 design (what the simulator publishes on robot_description).")
    add_design_arguments(parser)
    parser.add_argument("--peduncle-height", type=float, default=DEFAULT_PEDUNCLE_HEIGHT_M, help="drawn height of the peduncle [m] (default 0.025)")
    parser.add_argument("--base-frame", default="base_link", help="name of the body link (default base_link)")
    parser.add_argument("--tail-joint", default="tail_joint", help="name of the tail joint (default tail_joint)")
    parser.add_argument("--body-mesh", default=BODY_MESH_URI, help=f"URI of the unit sphere mesh (default {BODY_MESH_URI})")
    parser.add_argument("-o", "--output", required=True, help="the file to write; - for stdout")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        design = design_from_arguments(args)
        if not 0 < args.peduncle_height <= 0.2:
            raise ValueError(f"--peduncle-height = {args.peduncle_height!r} is invalid: must be in (0, 0.2] m")
        for flag, name in (("--base-frame", args.base_frame), ("--tail-joint", args.tail_joint)):
            if not name or any(c.isspace() for c in name):
                raise ValueError(f"{flag} = {name!r} is invalid: a non-empty name without spaces")
    except (DesignError, ValueError) as error:
        print(f"ucika-urdf: error: {error}", file=sys.stderr)
        return 2
    geometry = FishGeometry.from_design(design, FixedConstants(), args.peduncle_height)
    text = robot_urdf(geometry, LinkNames(base=args.base_frame, tail_joint=args.tail_joint), args.body_mesh)
    if args.output == "-":
        sys.stdout.write(text)
        return 0
    try:
        with open(args.output, "w", encoding="utf-8") as file:
            file.write(text)
    except OSError as error:
        print(f"ucika-urdf: error: cannot write {args.output}: {error.strerror or error}", file=sys.stderr)
        return 1
    print(f"ucika-urdf: wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
