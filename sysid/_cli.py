"""Shared pieces of the command-line entry points: the exit wrapper and the option parsers.

Every ``python -m sysid.*`` command parses its arguments, calls one library function and prints. A user
mistake (:class:`sysid.SysidError`) prints one line on stderr and exits 2; Ctrl-C exits 130 (outputs are
written atomically, so nothing half-written is left). :func:`run_main` is that wrapper, written once.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from sysid._errors import DataError, SysidError


def run_main(fn: Callable[[], int | None]) -> int:
    """Run ``fn`` and turn user mistakes into one line on stderr and exit status 2.

    Parameters
    ----------
    fn
        The command's body; its return value (``None`` counts as 0) is the exit status.

    Returns
    -------
    int
        0 (or ``fn``'s status) on success, 2 for a :class:`sysid.SysidError`, 130 when interrupted.
    """
    try:
        return int(fn() or 0)
    except SysidError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; nothing half-written was left behind", file=sys.stderr)
        return 130


def parse_mapping(text: str | None, what: str) -> dict[str, str]:
    """Parse ``a=b,c=d`` options (``--columns``, ``--units``, ``--transforms``).

    Parameters
    ----------
    text
        The option's value, or ``None``.
    what
        The option's name without dashes, for the error message.

    Returns
    -------
    dict
        Name -> value; empty for ``None`` or ``""``.
    """
    out: dict[str, str] = {}
    if not text:
        return out
    for part in text.split(","):
        if "=" not in part:
            raise DataError(f"{what}: '{part}' is not NAME=VALUE; write e.g. --{what} x=disp,f=force")
        k, v = part.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def parse_floats(text: str, what: str) -> list[float]:
    """Parse a comma-separated list of numbers (``--amplitudes 1,2.5,4``), naming the option on error."""
    try:
        return [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise DataError(f"--{what}: '{text}' is not a comma-separated list of numbers") from None


def parse_lags(text: str) -> dict[str, list[int]]:
    """Parse ``u1=0:4,u2=0:4,y=1:4`` (inclusive ranges; ``a:b:step`` and single lags allowed)."""
    out: dict[str, list[int]] = {}
    if not text:
        raise DataError("--lags is required, e.g. --lags u=0:4,y=1:4")
    for part in text.split(","):
        if "=" not in part:
            raise DataError(f"--lags: '{part}' is not NAME=RANGE; write e.g. u=0:4 (inclusive) or u=2")
        name, rng = (s.strip() for s in part.split("=", 1))
        try:
            bits = [int(b) for b in rng.split(":")]
        except ValueError:
            raise DataError(f"--lags: '{rng}' for '{name}' is not an integer range like 0:4") from None
        if len(bits) == 1:
            lags = bits
        elif len(bits) in (2, 3):
            step = bits[2] if len(bits) == 3 else 1
            lags = list(range(bits[0], bits[1] + 1, step))
        else:
            raise DataError(f"--lags: '{rng}' for '{name}' has too many ':'")
        if not lags or min(lags) < 0:
            raise DataError(f"--lags: '{rng}' for '{name}' gives no non-negative lags")
        out.setdefault(name, []).extend(lags)
    return out


def parse_hidden(text: str | Sequence[int]) -> tuple[int, ...]:
    """Parse ``10,10`` into hidden-layer widths."""
    if not isinstance(text, str):
        return tuple(int(h) for h in text)
    try:
        h = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise DataError(f"--hidden: '{text}' is not a comma-separated list of widths like 10,10") from None
    if not h or min(h) < 1:
        raise DataError(f"--hidden: '{text}' needs at least one layer of width >= 1")
    return h


# Options that several commands share, with one wording each.
def add_frame_option(parser: Any, role: str, default: str = "reference") -> None:
    """``--frame reference|scaled|FILE``; ``role`` says what the frame is for in this command."""
    parser.add_argument("--frame", default=default, metavar="reference|scaled|FILE",
                        help=f"{role}: the reference frame, the reference frame scaled (mass and stiffness) for "
                             f"the damper (scaled), or a JSON file with masses, stiffnesses, damping_ratio, "
                             f"damper_storey (default {default})")


def add_synthetic_option(parser: Any, prefix: str = "") -> None:
    """``--synthetic N``: train the inverse network on records simulated from the damper card too."""
    parser.add_argument("--synthetic", type=int, default=0, metavar="N",
                        help=f"{prefix}train on N records simulated from the --damper model (broadband motion, "
                             "random command over the data's range) plus the measured records whose command "
                             "changes (default 0: the records)")


def add_stride_option(parser: Any, default: int, why: str = "") -> None:
    """``--stride K``: train on every k-th regressor row."""
    parser.add_argument("--stride", type=int, default=default,
                        help=f"train on every k-th regressor row{why} (default {default})")



class Progress:
    """Per-epoch LM callback that prints a progress line every ``every`` epochs (to stderr)."""

    def __init__(self, label: str, every: int = 10, quiet: bool = False) -> None:
        self.label, self.every, self.quiet = label, every, quiet
        self.t0 = time.perf_counter()

    def __call__(self, s: Any) -> None:
        if self.quiet or s.epoch % self.every:
            return
        print(f"  [{self.label}] epoch {s.epoch:4d}  train mse {s.loss:.3e}  val mse {s.val_loss:.3e}  "
              f"mu {s.mu:.1e}  ({time.perf_counter() - self.t0:.1f} s)", file=sys.stderr, flush=True)

