"""``cell parts sheet``: one PNG with every face of every part, the target faces framed."""

from __future__ import annotations

import argparse
import json

HELP = "render every part's faces into one contact sheet PNG"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output PNG file")
    parser.add_argument("--ids", nargs="+", default=None, metavar="ID", help="only these part ids")


def main(args: argparse.Namespace) -> int:
    from cell.parts.sheet import write_contact_sheet

    path = write_contact_sheet(args.out, args.ids)
    print(json.dumps({"sheet": str(path)}))
    return 0
