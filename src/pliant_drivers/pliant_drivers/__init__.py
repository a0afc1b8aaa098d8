"""Pliant device drivers: one typed Protocol per device kind (:mod:`pliant_drivers.interfaces`),
backends found by name through Python entry points (:func:`pliant_drivers.registry.load`)."""

from __future__ import annotations
