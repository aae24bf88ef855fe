"""Everything with sockets, clocks and asyncio: MAVSDK sessions, streaming, the simulator."""
