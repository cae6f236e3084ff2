"""vprbench: robustness benchmark and harness for omnidirectional visual place recognition."""

__version__ = "0.1.0"
