"""``python -m sysid.fit SUBCOMMAND ...``: fit damper models and networks; thin CLI over the library.

Subcommands live in private modules ``sysid/fit/_<name>.py``, each exposing ``add_parser(subparsers)``
and ``run(args) -> int``. User mistakes (:class:`sysid.SysidError`) print one line and exit 2.
"""

from __future__ import annotations

import argparse
import importlib

from sysid._cli import parse_mapping, run_main

__all__ = ["build_parser", "main", "parse_mapping"]

#: subcommand -> module
SUBCOMMANDS = {
    "bouc-wen": "sysid.fit._bouc_wen",
    "narx": "sysid.fit._narx",
    "inverse": "sysid.fit._networks",
    "reference": "sysid.fit._networks",
    "tune": "sysid.fit._tune",
    "nn-mrc": "sysid.fit._loop",
    "tune-loop": "sysid.fit._tune_loop",
    "pipeline": "sysid.fit._pipeline",
}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of all available subcommands."""
    ap = argparse.ArgumentParser(prog="python -m sysid.fit", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True, metavar="{" + ",".join(SUBCOMMANDS) + "}")
    seen = set()
    for mod_name in SUBCOMMANDS.values():
        if mod_name in seen:
            continue
        seen.add(mod_name)
        try:
            mod = importlib.import_module(mod_name)
        except ModuleNotFoundError as exc:
            if exc.name == mod_name:
                continue  # subcommand not available in this build
            raise
        mod.add_parser(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = build_parser().parse_args(argv)
    return run_main(lambda: args.run(args))

