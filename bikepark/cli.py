"""bikepark's command-line interface (click). Each command parses its arguments, calls
one library function, and turns a library error into a click error (exit code 2 for
bad input)."""

from __future__ import annotations

import click

from . import __version__


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="bikepark")
def main() -> None:
    """Batch experiments and reports for the polar-coordinate parking law of the
    kinematic bicycle (Todorovski, Kim, Astolfi, Krstic)."""
