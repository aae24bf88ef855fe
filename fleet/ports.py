"""UDP ports for GCS links that vehicles write to, as PX4 SITL instance i writes to 14540 + i.

Why not let MAVSDK dial each vehicle (``udpout://``)? MAVSDK binds those sockets to port 0 with
address reuse, and Linux then may give two of them the same local port: one drone's replies
reach the other socket (measured: 1 run in 4 with 200 drones over 4 GCS processes lost one drone's
whole downlink). Listening (``udpin://``) on ports we checked are free avoids the shared port.
"""

from __future__ import annotations

import random
import socket
from pathlib import Path

#: Where blocks are looked for: above the well-known and common service ports, below the
#: kernel's ephemeral range (read from /proc where it exists), so no autobind lands in them.
LOWEST_PORT = 20000
ATTEMPTS = 200


def _ephemeral_low() -> int:
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768


def free_port_block(n: int, host: str = "127.0.0.1") -> int:
    """First of ``n`` consecutive UDP ports on ``host`` that no socket holds now (each is bound
    once, without address reuse, to prove it). Raises OSError when none is found."""
    high = _ephemeral_low() - n
    if high <= LOWEST_PORT:
        raise OSError(f"no room for {n} consecutive UDP ports below the ephemeral range")
    rng = random.SystemRandom()
    for _ in range(ATTEMPTS):
        base = rng.randrange(LOWEST_PORT, high)
        held = []
        try:
            for port in range(base, base + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                held.append(s)
                s.bind((host, port))
            return base
        except OSError:
            continue
        finally:
            for s in held:
                s.close()
    raise OSError(f"no {n} consecutive free UDP ports found on {host}")


def listen_urls(base: int, n: int, host: str = "127.0.0.1") -> list[str]:
    """MAVSDK URLs that listen on ``base`` .. ``base + n - 1``, one per drone."""
    return [f"udpin://{host}:{base + i}" for i in range(n)]
