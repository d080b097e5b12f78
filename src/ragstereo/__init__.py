"""ragstereo: continual stereo matching with Reusable Architecture Growth."""

__version__ = "0.1.0"
