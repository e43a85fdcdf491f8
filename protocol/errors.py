"""The error for input a user handed us (a file, a flag, an endpoint) that cannot be used.

Every loader and checker here raises a subclass, with a message that names what is wrong;
the ``asr-swarm`` dispatcher prints it as one line and exits with status 2. Frames off the
mesh, the bus or the modem are not user input: they have their own errors and are counted.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input; ``str(exc)`` is the whole one-line message."""
