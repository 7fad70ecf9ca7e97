"""Connections to MAVLink systems, and routing of what they send by source ids.

A link is one transport, named by a pymavlink connection string:
- ``udpout:HOST:PORT`` (``udp:`` is pymavlink's ``udpin``): we send first, as to
  ArduPilot's SITL or the shim, and talk to that endpoint only;
- ``udpin:HOST:PORT``: we listen; each system expected on the link is answered at
  the first address it was heard from (``--peer latest`` follows it instead);
- ``tcp:HOST:PORT`` (ArduPilot SITL instance i is tcp:127.0.0.1:5760+10i) or a
  serial device (``/dev/ttyUSB0[,baud]``, ``COM3``): one peer by nature.

Nobody else is ever answered: a datagram from an address that is not a peer is
counted and dropped unread, so a flood from a thousand ports costs a counter, not
a reply. Every link parses with :class:`Signing`'s parsers, which share one replay
state per system across links and addresses. The :class:`Router` reads every link
in one I/O thread, a bounded number of datagrams per link per wake, and delivers
a system's messages only from the link that system was assigned to. While a tick
runs, that thread stands aside (:meth:`Router.aside`).
"""
from __future__ import annotations

# the link layer's one way in: its parts by concern, every name re-exported here
from .router import GCS_HEARTBEAT_PERIOD_S, RouteCounts, Router
from .signing import (GCS_COMPID, GCS_SYSID, SIGNING_EPOCH_S, Signing, _GuardedMAVLink, frame_sysid, is_signed,
                      signing_time_now)
from .transports import (READ_LIMIT, Encoder, Link, LinkCounts, LinkError, MavMessage, PeerPolicy, StreamLink,
                         UdpLink, _packed, _Parsing, datagrams, open_link, split_host_port)

__all__ = ["GCS_COMPID", "GCS_HEARTBEAT_PERIOD_S", "GCS_SYSID", "READ_LIMIT", "SIGNING_EPOCH_S", "Encoder", "Link",
           "LinkCounts", "LinkError", "MavMessage", "PeerPolicy", "RouteCounts", "Router", "Signing", "StreamLink",
           "UdpLink", "_GuardedMAVLink", "_Parsing", "_packed", "datagrams", "frame_sysid", "is_signed",
           "open_link", "signing_time_now", "split_host_port"]
