"""The render service: a FastAPI web API over the ``renderer`` library (see docs/service.md)."""

__version__ = "0.1.0"
