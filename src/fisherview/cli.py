"""The ``fisherview`` command line: parses options and calls the library.

Every :class:`~fisherview.errors.InputError` becomes one ``error: ...`` line on stderr
and exit code 2, with nothing half-written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import InputError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: same one-line contract
        raise InputError(f"{self.prog}: {message}")


def cmd_info(args):
    from .terrain import Terrain
    t = Terrain.from_geotiff(args.dem, resolution=args.resolution, roi=args.roi)
    xmin, ymin, xmax, ymax = t.bounds
    zlo, zhi = t.elevation_range
    ny, nx = t.shape
    lines = [
        f"file:           {args.dem}",
        f"source CRS:     {t.source_crs}",
        f"working CRS:    {t.crs}" + ("" if t.crs == t.source_crs else "  (reprojected: the DEM is not in metres)"),
        f"size:           {nx} x {ny} cells",
        f"resolution:     {t.resolution:g} m",
        f"bounds:         x {xmin:.1f} .. {xmax:.1f}, y {ymin:.1f} .. {ymax:.1f} (m)",
        f"elevation:      {zlo:.1f} .. {zhi:.1f} m",
        f"valid cells:    {int(t.roi_mask.size - (~(t.elevation == t.elevation)).sum())} of {t.roi_mask.size}",
        f"ROI area:       {t.roi_area_m2 / 1e4:.2f} ha ({int(t.roi_mask.sum())} cells)",
    ]
    print("\n".join(lines))
    return 0


def cmd_demo(args):
    from .demo import run_demo
    return run_demo(Path(args.out), quick=args.quick)


def build_parser():
    p = _Parser(prog="fisherview", description="Fisher-information based planning for aerial photogrammetry.")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    sub.required = True

    s = sub.add_parser("info", help="describe a DEM (CRS, size, resolution, bounds, ROI area)")
    s.add_argument("dem", help="DEM GeoTIFF")
    s.add_argument("--roi", default=None, help="GeoJSON (WGS84) or KML polygon")
    s.add_argument("--resolution", type=float, default=None, help="resample to this cell size (m)")
    s.set_defaults(func=cmd_info)

    s = sub.add_parser("demo", help="the main job on the built-in valley, pictures in OUT")
    s.add_argument("--out", default="demo-output")
    s.add_argument("--quick", action="store_true", help="small sizes (CI)")
    s.set_defaults(func=cmd_demo)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        return int(args.func(args) or 0)
    except InputError as exc:
        msg = " ".join(str(exc).split())
        print(f"error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
