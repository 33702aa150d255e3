"""The ``fault-injector`` command line (click only)."""

from __future__ import annotations

import click

from adsmon import __version__


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="fault-injector")
def main() -> None:
    """fault-injector: emulate redundant air-data probes and corrupt some of them."""
