"""GCS ports for vehicles to write to: a block nobody holds, so no two links share a port."""

from __future__ import annotations

import socket

import fleet.ports
from fleet.ports import free_port_block, listen_urls


def test_block_avoids_a_port_someone_holds(monkeypatch):
    b = free_port_block(16)
    held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    held.bind(("127.0.0.1", b + 3))
    # Only blocks of 8 starting at b .. b+7 may be drawn; those from b to b+3 contain the held port.
    monkeypatch.setattr(fleet.ports, "LOWEST_PORT", b)
    monkeypatch.setattr(fleet.ports, "_ephemeral_low", lambda: b + 16)
    try:
        for _ in range(20):
            assert b + 4 <= free_port_block(8) <= b + 7
    finally:
        held.close()


def test_listen_urls_one_per_drone():
    assert listen_urls(20000, 3) == ["udpin://127.0.0.1:20000", "udpin://127.0.0.1:20001", "udpin://127.0.0.1:20002"]
