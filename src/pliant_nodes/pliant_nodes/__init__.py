"""Pliant ROS 2 nodes: each module holds one Node subclass and its main().

Callbacks convert messages, call pliant_core and publish; topic names and QoS come from the
interface contract (pliant_core.contract) through :mod:`pliant_nodes.interfaces`.
"""

from __future__ import annotations
