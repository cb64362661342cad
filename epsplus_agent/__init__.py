"""epsplus-agent: energy-constrained online coverage (ε*+) for MAVLink vehicles."""

__version__ = "0.1.0"
