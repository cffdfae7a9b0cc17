"""drake_afc: adaptive fuzzy force control of a redundant arm, as a Drake block diagram."""

__version__ = "0.1.0"
