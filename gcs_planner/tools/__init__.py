"""Tools around the ground station: :mod:`~gcs_planner.tools.faultproxy`, the
fault-injection UDP proxy (``python -m gcs_planner.tools.faultproxy``)."""
