"""``graff objects``: list, show, export and import object assets."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from graff.io import write_json
from graff.objects.asset import TILT_AXES
from graff.objects.compare import compare_with_paper, format_row
from graff.objects.mesh_import import DEFAULT_SIZE, import_mesh
from graff.objects.registry import list_objects, resolve_object

_SPEC_HELP = (
    "object: a built-in name (mug, or mug-3 for seed 3), contactdb:NAME, an exported "
    "object folder or a mesh file"
)
_TABLE_COLUMNS = (
    ("name", "name"),
    ("category", "category"),
    ("split", "split"),
    ("source", "source"),
    ("pieces", "pieces"),
    ("affordance_points", "affordance points"),
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``objects`` command group to the ``graff`` parser."""
    parser = subparsers.add_parser(
        "objects",
        help="object assets: list, show, export, import",
        description="Object assets: built-in procedural objects, ContactDB scans, meshes.",
    )
    actions = parser.add_subparsers(dest="objects_command", metavar="ACTION", required=True)

    listing = actions.add_parser(
        "list",
        help="list available objects",
        description="One row per built-in category (seed 0) and per ContactDB object found.",
    )
    listing.add_argument("--json", action="store_true", help="print a JSON list of summaries")
    add_contactdb_option(listing)
    listing.set_defaults(func=_list)

    compare = actions.add_parser(
        "compare",
        help="built-in categories beside the paper's objects: sizes and contact coverage",
        description=(
            "For each built-in category (seed 0 and the typical instance): extents at rest "
            "(cm, longest first) against the paper's, and contact coverage (share of the "
            "surface with contact > 0.5) against its ContactDB counterpart where the "
            "ContactDB folder has one."
        ),
    )
    compare.add_argument("--out", type=Path, metavar="FILE.json", help="also write JSON here")
    add_contactdb_option(compare)
    compare.set_defaults(func=_compare)

    symmetry = actions.add_parser(
        "symmetry",
        help="how much each object's look says where its contact map is, over its yaws",
        description=(
            "For each object: how far its shape is from symmetric about the vertical over "
            "its yaw range (cm, area-weighted mean distance of the turned surface to the "
            "original), and the best surface IoU with the affordance region of a map that "
            "cannot tell the turn (the contact map averaged over the range): near 1 where "
            "the look need not tell, low where a symmetric shape hides a one-sided map."
        ),
    )
    symmetry.add_argument(
        "names", nargs="*", metavar="OBJECT",
        help="objects (default: the built-in seen categories and the ContactDB scans found)",
    )  # fmt: skip
    symmetry.add_argument("--out", type=Path, metavar="FILE.json", help="also write JSON here")
    add_contactdb_option(symmetry)
    symmetry.set_defaults(func=_symmetry)

    show = actions.add_parser(
        "show",
        help="render an object with its contact map",
        description="Render an object's mesh, coloured by contact (grey 0 to red 1), to a PNG.",
    )
    show.add_argument("name", help=_SPEC_HELP)
    show.add_argument("--out", required=True, type=Path, metavar="FILE.png", help="image to write")
    add_contactdb_option(show)
    show.set_defaults(func=_show)

    export = actions.add_parser(
        "export",
        help="write an object as an asset folder",
        description=(
            "Write an object (mesh, contact map, collision pieces) as an asset folder; "
            "--rename, --scale and --tilt write a variant of it (e.g. the flashlight, long "
            "along x, stood on its end: --tilt 90 --tilt-axis y)."
        ),
    )
    export.add_argument("name", help=_SPEC_HELP)
    export.add_argument("dir", type=Path, help="folder to write (created)")
    export.add_argument("--rename", metavar="NAME", help="the variant's name")
    export.add_argument(
        "--scale", type=float, help="the variant's simulated scale (default: the object's)"
    )
    export.add_argument(
        "--tilt",
        type=float,
        default=0.0,
        metavar="DEG",
        help="tip the geometry by DEG about the object's --tilt-axis, then rest it on the "
        "table (the pose is kept, not checked for stability)",
    )
    export.add_argument(
        "--tilt-axis",
        choices=sorted(TILT_AXES),
        default="x",
        help="object-frame axis of --tilt",
    )
    add_contactdb_option(export)
    export.set_defaults(func=_export)

    mesh = actions.add_parser(
        "import",
        help="import a mesh file as a novel object",
        description=(
            "Import an OBJ/STL/PLY/GLB mesh: stable rest pose, size normalisation, convex "
            "decomposition (CoACD, cached). Writes an asset folder without a contact map."
        ),
    )
    mesh.add_argument("mesh", type=Path, help="mesh file (.obj, .stl, .ply, .glb)")
    mesh.add_argument("--name", help="object name (default: the file's stem)")
    mesh.add_argument("--out", required=True, type=Path, metavar="DIR", help="folder to write")
    mesh.add_argument(
        "--size",
        type=float,
        default=DEFAULT_SIZE,
        help=f"longest extent in metres (default: {DEFAULT_SIZE})",
    )
    mesh.set_defaults(func=_import)


def add_contactdb_option(parser: argparse.ArgumentParser) -> None:
    """The ContactDB folder option, the same in every command that resolves objects."""
    parser.add_argument(
        "--contactdb-root",
        "--contactdb",
        dest="contactdb_root",
        type=Path,
        metavar="DIR",
        help="ContactDB folder (default: $GRAFF_CONTACTDB or ../shared/contactdb)",
    )


def _list(args: argparse.Namespace) -> int:
    rows = list_objects(args.contactdb_root)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    table = [[str(row[key]) for key, _ in _TABLE_COLUMNS] for row in rows]
    headers = [title for _, title in _TABLE_COLUMNS]
    widths = [max(len(cell) for cell in column) for column in zip(headers, *table, strict=True)]
    for line in (headers, *table):
        cells = (cell.ljust(width) for cell, width in zip(line, widths, strict=True))
        print("  ".join(cells).rstrip())
    return 0


def _compare(args: argparse.Namespace) -> int:
    rows = compare_with_paper(args.contactdb_root)
    print(f"{'category':12s} {'paper cm':>18s} {'typical cm':>18s} {'cov':>5s} {'contactdb':>9s}")
    for name, row in rows.items():
        paper, typical, coverage, real = format_row(row)
        print(f"{name:12s} {paper:>18s} {typical:>18s} {coverage:>5s} {real:>9s}")
    if args.out:
        command = "graff objects compare --out " + str(args.out)
        write_json(args.out, {"command": command, "per_category": rows})
    return 0


def _symmetry(args: argparse.Namespace) -> int:
    from graff.io import command_line
    from graff.objects.builtin import CATEGORIES
    from graff.objects.contactdb import contactdb_names
    from graff.objects.registry import CONTACTDB_PREFIX
    from graff.objects.symmetry import symmetry_row

    names = args.names or [
        *(name for name, spec in CATEGORIES.items() if spec.split == "seen"),
        *(CONTACTDB_PREFIX + name for name in contactdb_names(args.contactdb_root)),
    ]
    rows = {}
    print(f"{'object':22s} {'yaws':>9s} {'asymmetry cm':>12s} {'yaw-blind IoU':>13s}")
    for name in names:
        row = symmetry_row(resolve_object(name, contactdb_root=args.contactdb_root))
        rows[name] = row
        low, high = row["yaw_range_deg"]
        blind = "-" if row["yaw_blind_iou"] is None else f"{row['yaw_blind_iou']:.3f}"
        yaws = f"{low:.0f}-{high:.0f}"
        print(f"{name:22s} {yaws:>9s} {row['yaw_symmetry_error_cm']:12.2f} {blind:>13s}")
    if args.out:
        write_json(args.out, {"command": command_line(), "symmetry": rows})
    return 0


def _show(args: argparse.Namespace) -> int:
    from graff.objects.render import render_asset  # imports matplotlib: only when drawing

    asset = resolve_object(args.name, contactdb_root=args.contactdb_root)
    print(render_asset(asset, args.out, title=asset.name))
    return 0


def _export(args: argparse.Namespace) -> int:
    asset = resolve_object(args.name, contactdb_root=args.contactdb_root)
    if args.rename or args.scale is not None or args.tilt:
        if not args.rename:
            raise ValueError("a variant (--scale or --tilt) needs its own name: --rename NAME")
        asset = asset.variant(
            args.rename, scale=args.scale, tilt_deg=args.tilt, tilt_axis=args.tilt_axis
        )
    if args.tilt:
        from graff.sim.rest import rest_drift

        drift = rest_drift(asset)
        if not drift.rests:
            print(
                f"warning: {asset.name} does not rest as posed: left alone on the table it "
                f"tips {drift.tilt_deg:.0f} degrees and slides {100 * drift.shift_m:.1f} cm "
                "in a second (written anyway; try another --tilt)",
                file=sys.stderr,
            )
    print(asset.save(args.dir))
    return 0


def _import(args: argparse.Namespace) -> int:
    asset = import_mesh(args.mesh, name=args.name, size=args.size)
    print(asset.save(args.out))
    return 0
