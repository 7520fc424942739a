"""Command line: ``jaxcab demo``."""

from __future__ import annotations

import argparse


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="jaxcab", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="run the demo on the embedded default lens")
    demo.add_argument("--out", default="jaxcab_demo", help="output folder (default: jaxcab_demo)")
    args = parser.parse_args(argv)
    if args.command == "demo":
        from jaxcab.demo import run_lens_demo

        run_lens_demo(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
