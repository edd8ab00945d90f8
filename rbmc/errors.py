"""rbmc's error classes.

``InputError`` is the one class for bad user input (a config key, a sites file, a model argument
out of its documented range): its message is one line naming the field or path and what is
allowed. The CLI reports exactly these (and I/O or decode errors) as one line; any other
exception, an internal ``ValueError`` included, is a bug and keeps its traceback.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input: the message names the field (or file) and the allowed values or range."""
