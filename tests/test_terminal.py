"""The live status table: group names, no negative zero, the plan warnings under it."""

from __future__ import annotations

from rich.console import Console

from gcs_planner.app.daemon import VehicleStatus
from gcs_planner.planning.layout import NO_TARGETS_GROUP, SHARED_GROUP
from gcs_planner.app.terminal import status_table


def _row(sysid: int, group: int | None, pos: tuple[float, float, float], dist: float | None) -> VehicleStatus:
    return VehicleStatus(sysid=sysid, link=0, flavour="ardupilot", mode="AUTO", armed=True, lost=False, planned=True,
                         position_m=pos, group=group, circle_distance_m=dist, last_upload="ok 120 ms verified")


def _render(renderable) -> str:
    console = Console(width=160, record=True, color_system=None)
    console.print(renderable)
    return console.export_text()


def test_table_names_the_shared_and_idle_circles_and_never_prints_minus_zero() -> None:
    rows = [_row(1, SHARED_GROUP, (-0.3, 12.0, 100.0), -0.4), _row(2, NO_TARGETS_GROUP, (5.0, -0.2, 99.6), 3.0), _row(3, 2, (1, 2, 3), None)]
    text = _render(status_table(rows, tracks=201, plans=4))
    lines = {ln.split("│")[1].strip(): ln for ln in text.splitlines() if ln.count("│") > 5}
    assert "shared" in lines["1"] and "-2" not in lines["1"]
    assert "idle" in lines["2"] and "-1" not in lines["2"]
    assert "0, 12, 100" in lines["1"] and "+0" in lines["1"]
    assert "-0" not in text
    assert "201 tracks, 4 plan(s)" in text
    assert "plan warning" not in text  # no panel without warnings
    assert "planning" not in text


def test_the_title_says_while_a_plan_is_computed() -> None:
    text = _render(status_table([_row(1, 0, (0, 0, 100), 0)], tracks=5000, plans=3, planning="planning (period) for 4 s"))
    assert "5000 tracks, 3 plan(s), planning (period) for 4 s" in text


def test_warnings_panel_shows_the_count_and_the_first_few() -> None:
    warnings = [f"vehicle {k}: dropped 2 transition waypoint(s) outside the geofence" for k in range(1, 8)]
    text = _render(status_table([_row(1, 0, (0, 0, 100), 0)], tracks=10, plans=2, warnings=warnings, max_warnings=3,
                                footer="simulated 1:00 / 2:00"))
    assert "7 plan warning(s):" in text
    assert "vehicle 1: dropped" in text and "vehicle 3: dropped" in text and "vehicle 4: dropped" not in text
    assert "... and 4 more (in the log)" in text
    assert text.rstrip().endswith("simulated 1:00 / 2:00")


def test_long_notes_wrap_in_their_own_columns_and_the_headers_never_do() -> None:
    """A stale position, an operator's aircraft and a failed upload (long cells) on a 118-column terminal: the notes
    wrap inside their columns; every header and the short columns stay on one line (a CI run on a loaded machine had
    "to circle (m)" broken over two lines by such notes)."""
    from dataclasses import replace

    long_row = replace(_row(2, SHARED_GROUP, (365.0, -39.0, 100.0), -29.0), position_note="position stale for 3.4 s",
                       control="operator", last_upload="upload failed: no MISSION_ACK after 5 tries",
                       camera="gimbal v2 p-16 y357 at p-16 y359")
    console = Console(width=118, record=True, color_system=None)
    console.print(status_table([_row(1, SHARED_GROUP, (0, 0, 100), 0), long_row], tracks=3, plans=1))
    text = console.export_text()
    header = next(ln for ln in text.splitlines() if "sys" in ln and "┃" in ln)
    for col in ("sys", "link", "autopilot", "mode", "state", "E, N, alt (m)", "group", "to circle (m)", "last upload", "camera"):
        assert col in header, (col, text)
    assert max(len(ln.rstrip()) for ln in text.splitlines()) <= 118 and text.count("┓") == 1
    row2 = [ln for ln in text.splitlines() if ln.startswith("│   2 ")]
    assert len(row2) == 1 and "365, -39, 100" in row2[0] and "shared" in row2[0] and "-29" in row2[0], text
    cells = " ".join(" ".join(ln.split("│")[5].split()) for ln in text.splitlines() if ln.count("│") > 5)
    assert "(not planned for: position stale for 3.4 s) operator" in cells, text  # the state column, wrapped
