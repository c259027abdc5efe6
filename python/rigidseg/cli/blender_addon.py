"""``rigidseg blender-addon``: the Blender add-on as a zip to install from disk."""
from __future__ import annotations

import argparse

EXAMPLES = """examples:
  rigidseg blender-addon --out rigidseg_addon.zip

Then in Blender: Edit > Preferences > Add-ons > Install from Disk (the zip), enable
"rigidseg: rigid parts of an animated mesh", select an animated mesh and run
Object > Rigid parts (rigidseg). Blender's Python must be able to import rigidseg: see
the README, "Use it from Blender / Houdini / Maya".
"""

ADDON_NAME = "rigidseg_addon"


def add_parser(sub) -> None:
    p = sub.add_parser("blender-addon", help="write the Blender add-on as a zip",
                       description="Write the Blender add-on (Object > Rigid parts) as a zip for "
                                   "Blender's Install from Disk.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="rigidseg_addon.zip", help="the zip to write (default rigidseg_addon.zip)")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(run=run)


def write_addon_zip(out) -> "Path":
    """The add-on (``rigidseg/blender/addon/__init__.py``) zipped as ``rigidseg_addon/``."""
    import zipfile
    from importlib import resources
    from pathlib import Path

    from ..atomic import atomic_file

    source = resources.files("rigidseg.blender").joinpath("addon", "__init__.py").read_bytes()
    out = Path(out)
    with atomic_file(out) as fh, zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(f"{ADDON_NAME}/__init__.py", source)
    return out


def run(args) -> int:
    from ..atomic import check_output
    from ..errors import InputError

    out = check_output(args.out, overwrite=True, folder=False)
    if out.suffix.lower() != ".zip":
        raise InputError(f"{out}: the add-on is written as a .zip")
    write_addon_zip(out)
    if not args.quiet:
        print(f"wrote {out}: install it in Blender (Edit > Preferences > Add-ons > Install from Disk)")
    return 0
