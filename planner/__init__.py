"""Pure computation for drone light shows: formations, assignment, trajectories, safety.

Nothing here opens sockets, starts tasks or reads clocks; see README's architecture section.
"""
