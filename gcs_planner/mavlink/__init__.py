"""Everything that touches pymavlink: links, and later the protocol clients."""

from .link import Fault, Link, LinkStats, MavMessage, MemoryLink, PymavlinkLink, mavlink2, open_link

__all__ = ["Fault", "Link", "LinkStats", "MavMessage", "MemoryLink", "PymavlinkLink", "mavlink2", "open_link"]
