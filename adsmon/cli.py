"""The ``adsmon`` command line (click only: parse options, call the library, set exit codes)."""

from __future__ import annotations

import click

from . import __version__


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="adsmon")
def main() -> None:
    """adsmon: air-data sensor monitor (fault detection and isolation of airspeed, AoA, sideslip)."""


@main.command()
@click.option("--seconds", default=60.0, show_default=True, help="Length of the synthetic flight, s.")
@click.option("--seed", default=7, show_default=True, help="Noise seed.")
def demo(seconds: float, seed: int) -> None:
    """The paper's Fig. 3 on a synthetic flight: a double runaway on AoA probes 1 and 2.

    Runs the adaptive EKF, the plain 3-channel EKF and the median voter, and prints what each
    isolated and how far its AoA estimate ends from the truth.

    Example: adsmon demo --seconds 60
    """
    from .demo import fig3_comparison

    for line in fig3_comparison(seconds, seed):
        click.echo(line)
