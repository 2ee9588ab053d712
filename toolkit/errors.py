"""The toolkit's exception for bad input.

Every check of user input raises :class:`ToolkitInputError` with a one-line message that names
the offending value. The command line turns it into exit status 2.
"""

from __future__ import annotations

__all__ = ["ToolkitInputError"]


class ToolkitInputError(ValueError):
    """Bad input: NaN or negative gains, an unknown robot or group, a malformed file.

    Examples
    --------
    >>> raise ToolkitInputError("kp must be finite, got nan")
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: kp must be finite, got nan
    """
