"""``BlindkitError``: the one base of every error blindkit raises on purpose.

Each of blindkit's error classes (``DataError``, ``RecipeError``, ``CheckpointError``,
``RemovalError``, ...) subclasses :class:`BlindkitError` *and* the built-in exception it always
was (``ValueError``, ``LookupError``, ...), so ``except ValueError`` in user code keeps working
and ``except BlindkitError`` catches every one of them. The ``blindkit`` command line catches
it once and prints its first line (``blindkit --verbose`` shows the rest); any other exception
is a bug, reported the same way with a hint to ``--verbose``.

Example:
    >>> from blindkit.data.errors import MaskError
    >>> issubclass(MaskError, BlindkitError) and issubclass(MaskError, ValueError)
    True
"""

from __future__ import annotations

__all__ = ["BlindkitError"]


class BlindkitError(Exception):
    """Base of blindkit's errors: a message of one line naming the file, key or option."""
