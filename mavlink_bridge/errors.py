"""The root of the MAVLink package's exceptions.

Every error raised on purpose by :mod:`mavlink_bridge` derives from :class:`MavlinkBridgeError`
as well as from the builtin that says what kind of failure it is (a bad setting is also a
``ValueError``, a link that gave up also a ``RuntimeError``), so a caller can catch either.
"""

from __future__ import annotations


class MavlinkBridgeError(Exception):
    """Something in the MAVLink package refused or failed; the message names what."""
