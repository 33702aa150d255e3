"""fault_injector: triplex emulation and probe faults for adsmon (knows nothing of the filter)."""
