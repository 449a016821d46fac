"""The ``watchpose`` command line: :func:`main` and one module per host sub-command
(``register(subparsers)`` + ``run(args)``). The CLI wires the wings together, so it may
import any of them; no wing imports the CLI."""

from edge.cli.app import build_parser, main

__all__ = ["build_parser", "main"]
