"""The package's version, in a module of its own: the log writer and the kernel's cache record
it, and importing it pulls in nothing else (``escortctl/__init__.py`` re-exports it)."""

__version__ = "0.1.0"
