"""Track table: ageing, de-duplication and nearest-neighbour gating."""

from __future__ import annotations

import numpy as np

from gcs_planner.tracks.table import TrackReport, TrackTable, TrackTableSettings


def test_named_reports_update_and_age_out() -> None:
    table = TrackTable(TrackTableSettings(timeout_s=5.0))
    table.update([TrackReport(t_s=0.0, track_id=7, position_m=(10, 20), velocity_m_s=(1, 0))])
    table.update([TrackReport(t_s=1.0, track_id=7, position_m=(11, 20), velocity_m_s=(1, 0)),
                  TrackReport(t_s=1.0, track_id=8, position_m=(50, 50))])
    assert len(table) == 2
    tr = table.tracks(now_s=3.0)
    assert tr.ids.tolist() == [7, 8]
    assert np.allclose(tr.positions_m[0], [13, 20])  # predicted two seconds on
    assert table.prune(5.5) == 0  # both last seen at 1.0: 4.5 s old
    assert table.prune(6.5) == 2
    assert len(table) == 0


def test_prune_drops_only_stale_tracks() -> None:
    table = TrackTable(TrackTableSettings(timeout_s=5.0))
    table.update([TrackReport(t_s=0.0, track_id=1, position_m=(0, 0)), TrackReport(t_s=4.0, track_id=2, position_m=(9, 9))])
    assert table.prune(6.0) == 1
    assert table.tracks().ids.tolist() == [2]


def test_duplicates_keep_the_newest() -> None:
    table = TrackTable()
    table.update([TrackReport(t_s=2.0, track_id=5, position_m=(2, 2)), TrackReport(t_s=1.0, track_id=5, position_m=(1, 1))])
    assert np.allclose(table.tracks().positions_m, [[2, 2]])
    table.update([TrackReport(t_s=1.5, track_id=5, position_m=(9, 9))])  # late and old
    assert np.allclose(table.tracks().positions_m, [[2, 2]])
    assert table.duplicates == 2


def test_reports_without_ids_are_gated() -> None:
    table = TrackTable(TrackTableSettings(gate_m=10.0))
    table.update([TrackReport(t_s=0.0, track_id=None, position_m=(0, 0), velocity_m_s=(5, 0)),
                  TrackReport(t_s=0.0, track_id=None, position_m=(100, 0))])
    assert len(table) == 2
    first = table.tracks().ids.tolist()
    # one second later: near the predictions of both tracks, plus a new one far away
    table.update([TrackReport(t_s=1.0, track_id=None, position_m=(6, 1)),
                  TrackReport(t_s=1.0, track_id=None, position_m=(101, -2)),
                  TrackReport(t_s=1.0, track_id=None, position_m=(300, 300))])
    tr = table.tracks()
    assert len(tr) == 3
    assert set(first) <= set(tr.ids.tolist())
    assert table.gated == 2
    assert np.allclose(tr.positions_m[tr.ids.tolist().index(first[0])], [6, 1])
