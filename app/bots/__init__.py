"""Synthetic participants that take part in a study over the server's real HTTP pages and websockets."""
