"""The one exception type of mdreg (``mdreg.Error``).

The native module ``mdreg._core`` turns C++ ``mdreg::Error`` into this class with the same
message; the pure-Python readers raise it too. It lives here, not in ``_core``, so that
``import mdreg`` works without the native module.
"""


class Error(RuntimeError):
    """A problem with an input (file, field, value), described in the message."""
