"""Write MAVLink telemetry logs (.tlog): each record an 8-byte big-endian receive time in
microseconds, then the packed MAVLink packet, as MAVProxy and QGroundControl write them."""

from __future__ import annotations

import os
import struct
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402


class TlogWriter:
    """Encode messages with pymavlink and append them to a .tlog.

    Parameters
    ----------
    path : str or Path
    system_id, component_id : int
        The sender's MAVLink ids (1, 1: an autopilot).

    Example
    -------
    >>> with TlogWriter("out.tlog") as w:                       # doctest: +SKIP
    ...     w.send(1.0, w.mav.attitude_encode(1000, 0.1, 0.05, 0, 0, 0, 0))
    """

    def __init__(self, path: str | Path, system_id: int = 1, component_id: int = 1) -> None:
        self._file = open(path, "wb")  # noqa: SIM115 - closed by close()
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)

    def send(self, receive_s: float, message) -> bytes:
        """Pack ``message`` and write it stamped with ``receive_s`` (UNIX or any clock, s)."""
        packet = message.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self._file.write(struct.pack(">Q", int(round(receive_s * 1e6))) + packet)
        return packet

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
