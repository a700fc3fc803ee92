"""``python -m sysid.fit SUBCOMMAND ...``: fit damper models and networks; thin CLI over the library.

Subcommands live in private modules ``sysid/fit/_<name>.py``, each exposing ``add_parser(subparsers)``
and ``run(args) -> int``. User mistakes (:class:`sysid.SysidError`) print one line and exit 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from sysid._errors import SysidError

#: subcommand -> module
SUBCOMMANDS = {
    "bouc-wen": "sysid.fit._bouc_wen",
    "narx": "sysid.fit._narx",
    "inverse": "sysid.fit._narx",
    "reference": "sysid.fit._narx",
    "tune": "sysid.fit._tune",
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
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except SysidError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; nothing half-written was left behind", file=sys.stderr)
        return 130


def parse_mapping(text: str | None, what: str) -> dict[str, str]:
    """Parse ``a=b,c=d`` options (``--columns``, ``--units``)."""
    from sysid._errors import DataError

    out: dict[str, str] = {}
    if not text:
        return out
    for part in text.split(","):
        if "=" not in part:
            raise DataError(f"{what}: '{part}' is not NAME=VALUE; write e.g. --{what} x=disp,f=force")
        k, v = part.split("=", 1)
        out[k.strip()] = v.strip()
    return out
