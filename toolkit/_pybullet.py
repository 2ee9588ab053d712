"""PyBullet, imported once without its build-time banner.

PyBullet's C extension prints ``pybullet build time: ...`` on file descriptor 2 when it is
first imported. Every ``sacpid`` command imports it (through the env registry), so the banner
would precede every message of the command line, error messages included. Importing it here
with stderr silenced keeps stderr for what the user needs to read. A failing import still
raises normally (the exception is printed after stderr is back).

Examples
--------
>>> from toolkit._pybullet import p
>>> p.GEOM_BOX == 3
True
"""

from __future__ import annotations

from toolkit._io import silence_c_stderr

__all__ = ["bullet_client", "p"]

with silence_c_stderr():
    import pybullet as p
    from pybullet_utils import bullet_client
