"""spfactory: datasets, models and evaluation for Semantic Placement."""

__version__ = "0.1.0"
