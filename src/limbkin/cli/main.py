"""The ``limbkin`` command line: a thin parser and dispatch.

Command groups live in their own modules: :mod:`.estimate` (estimate, batch, methods),
:mod:`.data` (convert, merge, reference, calibrate, export), :mod:`.study` (simulate,
evaluate, plot, reproduce, diagram, demo), :mod:`.service` (serve, replay, store),
:mod:`.summary` (summarize, features) and :mod:`.report` (report).  Every user mistake is reported as
one line ``limbkin: error: ...`` with exit status 2.
"""
from __future__ import annotations

import argparse
import os
import sys

from .. import __version__
from ..errors import InputError
from . import data, estimate, report, service, study, summary
from .common import fmt


def build_parser() -> tuple[argparse.ArgumentParser, dict]:
    """The parser and {command: function}."""
    p = argparse.ArgumentParser(prog="limbkin", **fmt(
        "Angular kinematics of a two-segment limb (upper arm + forearm) from accelerometers "
        "worn on the forearm (Villeneuve et al., IEEE Access 2017, and beyond)."))
    p.add_argument("--version", action="version", version=f"limbkin {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    commands = {}
    for group in (study, estimate, data, service, summary, report):
        commands.update(group.add_parsers(sub))
    return p, commands


def main(argv=None) -> int:
    parser, commands = build_parser()
    a = parser.parse_args(argv)
    try:
        commands[a.command](a)
    except InputError as e:
        print(f"limbkin: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:  # unreadable / unwritable paths named by the user
        print(f"limbkin: error: {e.filename or ''}: {e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("limbkin: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
