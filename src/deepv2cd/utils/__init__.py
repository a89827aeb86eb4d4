"""Small shared helpers: atomic file writes."""

from .atomic import atomic_directory, atomic_path, atomic_write_bytes, atomic_write_text

__all__ = ["atomic_directory", "atomic_path", "atomic_write_bytes", "atomic_write_text"]
