"""Live trials: trial rooms stepping the engine on a tick clock, the websocket protocol, `sartrust serve`."""
