"""Random mutations of configs/paper.yaml through `gcs-planner plan`: exit 0 or 2, never a traceback.

Two kinds of mutation: structural (a key deleted, a value replaced by one of
another type or an extreme one, an unknown key added, a list emptied or
duplicated) on the parsed document, written back as YAML; and textual (bytes
inserted, deleted or replaced in the YAML text: syntax errors, bad
indentation, broken unicode).  60 examples by default (``GCS_FUZZ_EXAMPLES``).
"""

from __future__ import annotations

import contextlib
import copy
import io
import os
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcs_planner.app import cli

BASE_TEXT = Path("configs/paper.yaml").read_text()
BASE = yaml.safe_load(BASE_TEXT)


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))


PATHS = [p for p in _paths(BASE) if p]

odd_values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1e308, -1e-308, 256, 65536, "", "nan", ".inf", "~", "0x10", "1e3"]),
    st.text(max_size=12),
    st.lists(st.integers(-1000, 1000), max_size=4),
    st.lists(st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=2, max_size=2), max_size=5),
    st.dictionaries(st.text(max_size=6), st.integers(), max_size=2),
)


@st.composite
def structural(draw):
    doc = copy.deepcopy(BASE)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(PATHS))
        parent = doc
        try:
            for k in path[:-1]:
                parent = parent[k]
            key = path[-1]
            parent[key]  # noqa: B018 - still there after an earlier mutation?
        except (KeyError, IndexError, TypeError):
            continue
        op = draw(st.sampled_from(["delete", "replace", "unknown", "empty", "duplicate"]))
        if op == "delete":
            del parent[key]
        elif op == "replace":
            parent[key] = draw(odd_values)
        elif op == "unknown" and isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=10))] = draw(odd_values)
        elif op == "empty":
            parent[key] = type(parent[key])() if isinstance(parent[key], (list, dict, str)) else None
        elif op == "duplicate" and isinstance(parent, list):
            parent.append(copy.deepcopy(parent[key]))
    return yaml.safe_dump(doc, allow_unicode=True)


@st.composite
def textual(draw):
    text = bytearray(BASE_TEXT.encode())
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(text)))
        op = draw(st.sampled_from(["insert", "delete", "replace"]))
        junk = draw(st.one_of(st.binary(min_size=1, max_size=6), st.sampled_from([b":", b"-", b"  ", b"\t", b"[", b"{", b"'", b"&a", b"*a", b"\n"])))
        if op == "insert":
            text[i:i] = junk
        elif op == "delete":
            del text[i : i + draw(st.integers(1, 20))]
        else:
            text[i : i + len(junk)] = junk
    return bytes(text)


@settings(
    max_examples=int(os.environ.get("GCS_FUZZ_EXAMPLES", "60")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@pytest.mark.slow
@given(doc=st.one_of(structural(), textual()))
def test_mutated_paper_config_gives_exit_0_or_2_and_no_traceback(doc):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "mutant.yaml"
        path.write_bytes(doc.encode() if isinstance(doc, str) else doc)
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = cli.main(["plan", str(path)])
    assert code in (0, 2), err.getvalue()
    assert "Traceback" not in err.getvalue() and "Traceback" not in out.getvalue()
    if code == 2:
        assert err.getvalue().strip(), "exit 2 must say why"
