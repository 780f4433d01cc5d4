"""Whole studies without a browser: `sartrust simulate` and `sartrust power` (docs/participants.md)."""
