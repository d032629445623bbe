"""The live web map: the state document built on the daemon's loop (:mod:`.state`) and its HTTP server (:mod:`.server`).

This package reads the daemon only through :class:`.state.DaemonView` and never
imports :mod:`gcs_planner.app`; :mod:`gcs_planner.app.web_map` wires the two.
"""
