"""Command line: argument parsing (`main`) and the command functions (`commands`); the only code that knows argparse."""

from mpcbench.cli.main import main

__all__ = ["main"]
