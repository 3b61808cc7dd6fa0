"""The library's PDDL parsers are built with lark's table cache in the user's cache directory: the second
process loads the tables instead of building them (1-3 s per parser kind), and parses the same."""

from __future__ import annotations

import os
import subprocess
import sys

from tests.conftest import ROOT

DOMAIN = ROOT / "services" / "frigg_autonomy" / "planning" / "domains" / "global_navigation.pddl"
PROBE = (
    "import time; t = time.perf_counter(); from planner import pddl_io; pddl_io.warm_parsers(); "
    "b = time.perf_counter() - t; d = pddl_io.parse_domain(%r); "
    "print(b, len(d.actions) if hasattr(d, 'actions') else d)"
)


def _probe(env: dict[str, str]) -> tuple[float, str]:
    p = subprocess.run([sys.executable, "-c", PROBE % str(DOMAIN)], capture_output=True, text=True, cwd=ROOT,
                       env=env, timeout=120, check=True)  # fmt: skip
    took, parsed = p.stdout.split(maxsplit=1)
    return float(took), parsed.strip()


def test_the_second_process_loads_the_parser_tables_from_the_cache(tmp_path):
    env = {**os.environ, "ROV_CACHE_DIR": str(tmp_path / "cache")}
    cold, first = _probe(env)
    files = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert len(files) == 2 and all(f.startswith(("pddl-domain-", "pddl-problem-")) for f in files), files
    warm, second = _probe(env)
    assert second == first  # the cached tables parse the same domain the same
    assert warm < cold, (warm, cold)  # loading the tables is cheaper than building them


def test_an_unwritable_cache_directory_falls_back_to_building_the_parsers(tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("not a directory")
    env = {**os.environ, "ROV_CACHE_DIR": str(blocked / "cache")}
    _took, parsed = _probe(env)
    assert parsed
