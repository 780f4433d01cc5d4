"""One trial in memory: its room, connections, the gate an input passes, the rows and
messages of a tick, the rerun of a failed tick, the controller seam, the websocket messages and
the tick clocks."""
