"""Bad numbers and missing aircraft on every command line: exit 2, one line, no traceback (issue 12)."""

from __future__ import annotations

import contextlib
import io
import json
import logging
import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.app.cli import _build_parser, main
from gcs_planner.config.loader import load_config
from gcs_planner.errors import SitlError
from sitl.cli import build_parser as sitl_parser
from sitl.cli import main as sitl_main

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.yaml"
CONFIG = str(PAPER)

# (command line before the option, option, kind): kind says which values are valid
SEED, POS_INT, NONNEG_INT, POS_FLOAT, FOV, SYSID, VEHICLES = "seed", "pos_int", "nonneg_int", "pos_float", "fov", "sysid", "vehicles"
GCS_FLAGS = [
    (["plan", CONFIG], "--seed", SEED),
    (["demo"], "--minutes", POS_FLOAT),
    (["demo"], "--speedup", POS_FLOAT),
    (["montecarlo"], "--seed", SEED),
    (["montecarlo"], "--maps", POS_INT),
    (["montecarlo"], "--minutes", POS_FLOAT),
    (["montecarlo"], "--workers", POS_INT),
    (["montecarlo"], "--snapshots", NONNEG_INT),
    (["montecarlo"], "--buildings", NONNEG_INT),
    (["montecarlo"], "--fov", FOV),
    (["montecarlo"], "--aircraft", VEHICLES),
    (["montecarlo"], "--targets", POS_INT),
    (["run", "--connect", "udp:127.0.0.1:14550"], "--duration", POS_FLOAT),
    (["run", "--connect", "udp:127.0.0.1:14550"], "--sysid", SYSID),
    (["run", "--connect", "udp:127.0.0.1:14550"], "--speedup", POS_FLOAT),
    (["--connect", "udp:127.0.0.1:14550"], "--duration", POS_FLOAT),
    (["--connect", "udp:127.0.0.1:14550"], "--sysid", SYSID),
]
SITL_FLAGS = [([CONFIG], "--seed", SEED), ([CONFIG], "--speedup", POS_FLOAT), ([CONFIG], "--vehicles", VEHICLES)]
BAD = {
    SEED: ["-1", "-100", "1.5", "nan", "x", ""],
    POS_INT: ["0", "-1", "2.5", "nan", "inf"],
    NONNEG_INT: ["-1", "1.5", "nan"],
    POS_FLOAT: ["0", "-1", "-0.5", "nan", "inf", "-inf", "x"],
    FOV: ["0", "-10", "180.5", "nan", "inf"],
    SYSID: ["0", "256", "-1", "1.5"],
    VEHICLES: ["0", "-3", "255", "2.5"],
}


def _expected(kind: str, text: str) -> int | float | None:
    """The documented contract: the value an option takes from ``text``, or None when it is refused."""
    whole = kind in (SEED, POS_INT, NONNEG_INT, SYSID, VEHICLES)
    try:
        value: int | float = int(text) if whole else float(text)
    except ValueError:
        return None
    if not math.isfinite(value):
        return None
    ok = {
        SEED: value >= 0,
        POS_INT: value >= 1,
        NONNEG_INT: value >= 0,
        POS_FLOAT: value > 0,
        FOV: 0 < value <= 180,
        SYSID: 1 <= value <= 255,
        VEHICLES: 1 <= value <= 254,
    }[kind]
    return value if ok else None


def _refused(run, argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as info:
        run(argv)
    err = capsys.readouterr().err
    assert info.value.code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize(("head", "flag", "kind"), GCS_FLAGS, ids=[f"{h[0]}{f}" for h, f, _ in GCS_FLAGS])
def test_gcs_planner_numeric_flags_refuse_bad_values(head, flag, kind, capsys) -> None:
    for value in BAD[kind]:
        line = _refused(main, [*head, f"{flag}={value}"], capsys)
        assert f"argument {flag}:" in line and "--help" in line, line


@pytest.mark.parametrize(("head", "flag", "kind"), SITL_FLAGS, ids=[f for _, f, _ in SITL_FLAGS])
def test_gcs_sitl_numeric_flags_refuse_bad_values(head, flag, kind, capsys) -> None:
    for value in BAD[kind]:
        line = _refused(sitl_main, [*head, f"{flag}={value}"], capsys)
        assert line.startswith("gcs-sitl: error: argument " + flag), line


@settings(max_examples=150, deadline=None)
@given(
    case=st.sampled_from([(False, *c) for c in GCS_FLAGS] + [(True, *c) for c in SITL_FLAGS]),
    value=st.one_of(
        st.integers(-10**6, 10**6).map(str),
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.sampled_from(["nan", "-nan", "inf", "1e3", "0x10", " 7", "+3", "", "-0", "1_000"]),
    ),
)
def test_every_numeric_flag_parses_a_valid_value_or_refuses_it_in_one_line(case, value) -> None:
    is_sitl, head, flag, kind = case
    parser = sitl_parser() if is_sitl else _build_parser()
    want = _expected(kind, value)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            args = parser.parse_args([*head, f"{flag}={value}"])
        except SystemExit as exc:
            text = err.getvalue()
            assert exc.code == 2 and want is None, f"{flag}={value!r} refused: {text}"
            assert len(text.strip().splitlines()) == 1 and f"argument {flag}:" in text, text
            return
    got = getattr(args, flag.lstrip("-"))
    assert want is not None, f"{flag}={value!r} accepted as {got!r}"
    assert got == want and type(got) is type(want)


@pytest.mark.slow
def test_negative_seed_through_the_console_script() -> None:
    exe = Path(sys.executable).with_name("gcs-planner")
    proc = subprocess.run([str(exe), "plan", CONFIG, "--seed", "-1"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "ValueError" not in proc.stderr
    assert proc.stderr.strip() == ("gcs-planner plan: error: argument --seed: a seed must be a whole number >= 0, got -1 "
                                   "(see gcs-planner plan --help)")


def test_montecarlo_out_has_a_default(capsys) -> None:
    args = _build_parser().parse_args(["montecarlo"])
    assert str(args.out) == "montecarlo-out"
    with pytest.raises(SystemExit):
        main(["montecarlo", "--help"])
    assert "montecarlo-out" in capsys.readouterr().out
    assert "montecarlo-out/" in (ROOT / ".gitignore").read_text().splitlines()


# --------------------------------------------------------------------------- no aircraft


@pytest.fixture
def no_vehicles(tmp_path: Path) -> Path:
    doc = yaml.safe_load(PAPER.read_text())
    doc["vehicles"] = []
    path = tmp_path / "empty-fleet.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _no_aircraft_line(err: str, path: Path) -> None:
    assert "Traceback" not in err
    line = next(ln for ln in err.splitlines() if "no aircraft" in ln)
    assert line.startswith(f"{path}: vehicles: no aircraft to simulate: add at least one entry under vehicles (line ")


def test_gcs_sitl_refuses_a_config_without_aircraft(no_vehicles: Path, capsys) -> None:
    assert sitl_main([str(no_vehicles), "--no-world"]) == 2
    _no_aircraft_line(capsys.readouterr().err, no_vehicles)


def test_demo_refuses_a_config_without_aircraft(no_vehicles: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--config", str(no_vehicles), "--out", str(out), "--minutes", "0.1"]) == 2
    _no_aircraft_line(capsys.readouterr().err, no_vehicles)
    assert not out.exists()  # refused before anything started


def test_montecarlo_refuses_a_config_without_aircraft(no_vehicles: Path, tmp_path: Path, capsys) -> None:
    assert main(["montecarlo", str(no_vehicles), "--maps", "1", "--minutes", "0.1", "--out", str(tmp_path / "mc"), "--quiet"]) == 2
    _no_aircraft_line(capsys.readouterr().err, no_vehicles)


def test_plan_without_aircraft_is_still_a_preview(no_vehicles: Path, tmp_path: Path) -> None:
    out = tmp_path / "plan.json"
    assert main(["plan", str(no_vehicles), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["layout"] == "groups" and len(doc["circles"]) == 3 and doc["assignments"] == []


def test_the_simulator_never_invents_an_aircraft(no_vehicles: Path) -> None:
    from sitl.sim import Simulation

    c = load_config(no_vehicles)
    with pytest.raises(SitlError, match="no aircraft to simulate"):
        Simulation(c.scenario, c.runtime.sitl, world=False)


def test_more_vehicles_than_configured_are_copies_of_the_last_with_a_warning(caplog) -> None:
    from sitl.sim import Simulation

    c = load_config(PAPER)
    s = c.scenario
    with caplog.at_level(logging.WARNING, logger="sitl.sim"):
        sim = Simulation(s, c.runtime.sitl, vehicles=5, world=False)
    try:
        assert sim.sysids() == [1, 2, 3, 4, 5]
        last = s.vehicles[-1]
        for k, v in enumerate(sim.vehicles[3:], 1):
            assert v.position_m == pytest.approx((last.position_m[0], last.position_m[1] + 20.0 * k))
            assert v.course_rad == last.course_rad and v.speed_m_s == last.speed_m_s
        assert any("3 vehicle(s) configured, 5 asked for: added sysid(s) 4, 5" in r.getMessage() for r in caplog.records)
        fewer = Simulation(s, c.runtime.sitl, vehicles=2, world=False)
        assert fewer.sysids() == [1, 2]
        fewer.close()
    finally:
        sim.close()
