"""The ``kneesim`` command line: :mod:`kneesim.cli.parser` reads the arguments, :func:`main` runs
the subcommand they name."""

from __future__ import annotations

import importlib
import os
import sys

from kneesim.cli.parser import build_parser

__all__ = ["build_parser", "main"]


def main(argv: list[str] | None = None) -> int:
    """Run ``kneesim ARGV``; returns the subcommand's exit status."""
    args = build_parser().parse_args(argv)
    run = args.run
    if isinstance(run, str):
        # The command line's one deferred import: the subcommand's module, with everything it
        # needs at its top, is loaded only when that subcommand runs (kneesim.cli.parser).
        module, function = run.split(":")
        run = getattr(importlib.import_module(module), function)
    try:
        return run(args)
    except BrokenPipeError:
        # The reader went away (`kneesim bag info BAG | head`): stop quietly, as ros2cli does.
        # Python flushes stdout again at exit; pointing it at /dev/null keeps that quiet too.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, what a shell reports for a writer killed by the pipe
