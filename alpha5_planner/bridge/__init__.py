"""The serial bridge to the arm (see docs/bridge.md)."""
