"""MAVLink networks: a system id is one byte, so a fleet of more drones is split over several
networks, each its own id space (its own UDP ports or radio). A drone is (network, system id);
the show calls it by one number, ``network * NUMBERS_PER_NETWORK + system id`` (network 0's
drones keep their system ids as numbers: drone 1005 is network 1's system id 5).
"""

from __future__ import annotations

import re
import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from urllib.parse import urlsplit

NUMBERS_PER_NETWORK = 1000
#: Drones a network may hold: system ids 1..254 (0 is broadcast, 255 a GCS's).
MAX_IDS_PER_NETWORK = 254
#: System ids a simulated network gives its vehicles: 1..200, clear of MAVSDK's GCS (245).
SIM_IDS_PER_NETWORK = 200


@dataclass(frozen=True)
class DroneId:
    network: int
    sysid: int

    @property
    def number(self) -> int:
        return self.network * NUMBERS_PER_NETWORK + self.sysid

    @classmethod
    def of(cls, number: int) -> DroneId:
        return cls(*divmod(number, NUMBERS_PER_NETWORK))

    def __str__(self) -> str:
        return f"drone {self.number}" + (f" (network {self.network}, id {self.sysid})" if self.network else "")


def sim_ids(count: int) -> list[DroneId]:
    """Network and system id of each of ``count`` simulated vehicles, SIM_IDS_PER_NETWORK a network."""
    return [DroneId(g // SIM_IDS_PER_NETWORK, g % SIM_IDS_PER_NETWORK + 1) for g in range(count)]


def number_ranges(numbers: list[int]) -> str:
    """Drone numbers as runs: ``1 to 200, 1001 to 1189``."""
    runs, numbers = [], sorted(numbers)
    for n in numbers:
        if runs and n == runs[-1][1] + 1:
            runs[-1][1] = n
        else:
            runs.append([n, n])
    return ", ".join(f"{a} to {b}" if b > a else str(a) for a, b in runs)


def expand_urls(urls: list[str]) -> list[str]:
    """MAVSDK URLs with port ranges written out: ``udpin://0.0.0.0:14540-14789`` is 250 URLs."""
    out = []
    for url in urls:
        m = re.fullmatch(r"(.*:)(\d+)-(\d+)", url)
        if m is None:
            out.append(url)
            continue
        first, last = int(m.group(2)), int(m.group(3))
        if not 0 < first <= last <= 65535 or last - first >= 10_000:
            raise ValueError(f"{url}: the port range must go up from 1 to at most 65535, 10,000 ports at most")
        out += [f"{m.group(1)}{p}" for p in range(first, last + 1)]
    return out


def heard_ids(
    urls: list[str], listen_s: float = 2.5, real: Callable[[], float] = time.monotonic
) -> dict[str, set[int]]:
    """The system ids heard on each ``udpin://`` URL within ``listen_s`` (MAVLink 1 and 2 headers
    read raw): what tells two drones on one network with the same id from a silent one. Other
    URLs are not listened to; a port that cannot be bound is left out."""
    socks = {}
    for url in urls:
        parts = urlsplit(url)
        if parts.scheme != "udpin" or parts.port is None:
            continue
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((parts.hostname or "0.0.0.0", parts.port))
        except OSError:
            s.close()
            continue
        s.setblocking(False)
        socks[s] = url
    heard = {url: set() for url in socks.values()}
    end = real() + listen_s
    try:
        while socks and (left := end - real()) > 0:
            ready, _, _ = select.select(list(socks), [], [], left)
            for s in ready:
                data = s.recv(2048)
                if len(data) > 5 and data[0] == 0xFD:
                    heard[socks[s]].add(data[5])
                elif len(data) > 3 and data[0] == 0xFE:
                    heard[socks[s]].add(data[3])
    finally:
        for s in socks:
            s.close()
    return heard


def why_missing(
    network: int,
    urls: list[str],
    answered: int,
    timeout_s: float,
    listen_s: float = 2.5,
    real: Callable[[], float] = time.monotonic,
) -> str:
    """One line on why fewer drones than links answered on a network: two links carrying the same
    system id (MAVSDK takes them for one drone), links nobody writes to, or neither seen. ``real``:
    the fleet clock's real time."""
    heard = heard_ids(urls, listen_s, real)
    where = f"network {network}: " if network else ""
    by_id: dict[int, list[str]] = {}
    for url, ids in heard.items():
        for i in ids:
            by_id.setdefault(i, []).append(url)
    twins = {i: u for i, u in by_id.items() if len(u) > 1}
    if twins:
        i, pair = min(twins.items())
        return (
            f"{where}{pair[0]} and {pair[1]} both carry system id {i}"
            + (f" ({len(twins) - 1} more ids twice)" if len(twins) > 1 else "")
            + "; give each drone of a network its own MAV_SYS_ID, or put them on different networks"
        )
    silent = [url for url, ids in heard.items() if not ids]
    if silent:
        more = f" and {len(silent) - 1} more" if len(silent) > 1 else ""
        return (
            f"{where}only {answered} of {len(urls)} drones answered within {timeout_s:g} s; nothing arrives on "
            f"{silent[0]}{more}; check that drone's power, link and port"
        )
    return f"{where}only {answered} of {len(urls)} drones answered within {timeout_s:g} s; check links and ports"
