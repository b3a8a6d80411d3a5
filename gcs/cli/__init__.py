"""The command-line front ends of formation-gcs, one module a command (``plan``, ``sitl``, ``run``,
``tui``, ``rehearse``) over the flight code in :mod:`gcs`; :func:`main` is the entry point."""

from .main import main

__all__ = ["main"]
