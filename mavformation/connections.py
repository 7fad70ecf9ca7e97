"""The connection strings a link can be opened from: pymavlink's own forms.

Kept apart (no I/O here) so that the mission parser checks a file's ``links:`` against
the same list the link layer opens. What each does is pymavlink's meaning of it.
"""
from __future__ import annotations

UDP_KINDS = ("udpout:", "udpin:", "udp:")            # our own socket: peers checked (mav.links.UdpLink)
STREAM_KINDS = ("tcp:", "tcpin:", "udpbcast:", "mcast:")  # through pymavlink's mavutil (mav.links.StreamLink)
SERIAL_KINDS = ("/dev/", "COM")                      # a serial device, [,BAUD]
ALL_KINDS = UDP_KINDS + STREAM_KINDS + SERIAL_KINDS
EXPECTED = ("udpout:HOST:PORT, udpin:HOST:PORT, udp:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, "
            "udpbcast:HOST:PORT, mcast:[HOST:PORT] or a serial device (/dev/..., COMn)[,BAUD]")


def known_kind(spec: str) -> bool:
    return spec.startswith(ALL_KINDS)
