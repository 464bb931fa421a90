"""Where an example writes its figure: into ./example_output (or --out DIR) by default, into docs/ with --docs,
so that the figures the documentation shows are regenerated on purpose only."""

import argparse
from pathlib import Path

DOCS = Path(__file__).parent.parent / "docs"


def target(name: str, description: str) -> Path:
    """The path of the example's figure ``name`` from the command line (the folder is made)."""
    parser = argparse.ArgumentParser(description=description.splitlines()[0])
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--out", type=Path, default=Path("example_output"), help="folder for the figure")
    where.add_argument("--docs", action="store_true", help="write the figure the documentation shows (docs/)")
    args = parser.parse_args()
    folder = DOCS if args.docs else args.out
    folder.mkdir(parents=True, exist_ok=True)
    return folder / name
