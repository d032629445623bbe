"""The application around the pure core: the ground-station daemon and its
assembly from a config, the command line, terminal output and the demo.

:mod:`~gcs_planner.app.daemon` (the planning loop over a fleet and a track
feed), :mod:`~gcs_planner.app.mission_record` (what it uploaded, kept across
restarts), :mod:`~gcs_planner.app.runtime` (a daemon from a scenario, its runtime
settings and connection strings; its clocks), :mod:`~gcs_planner.app.terminal`
(the live status table and log formats), :mod:`~gcs_planner.app.demo` (the
built-in SITL in-process plus the daemon), :mod:`~gcs_planner.app.web_map` (the live
web map, :mod:`gcs_planner.web`, wired to a daemon) and :mod:`~gcs_planner.app.cli`
(argument parsing; the only place that prints or exits).
"""
