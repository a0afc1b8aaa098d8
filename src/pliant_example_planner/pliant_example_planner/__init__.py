"""An example third-party shape planner for Pliant (entry point ``pliant.shape_planners``: ``even_arc``)."""
