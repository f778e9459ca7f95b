"""DeepSight workbench: latent world modelling for end-to-end driving (see README.md)."""

__version__ = "0.1.0"
