"""Pliant live view: the Foxglove WebSocket bridge and the per-task markers."""
