"""adsmon: air-data sensor monitor (analytical-redundancy FDI for airspeed, AoA and sideslip probes)."""

__version__ = "0.1.0"
