"""`rov gui` and `rov run --gui`: the HTTP address, loopback unless --allow-remote, bad values exit 2."""

from __future__ import annotations

import subprocess
import sys

import pytest

from rov.gui.main import parse_http
from tests.conftest import ROOT, TRANSIT_DEMO


@pytest.mark.parametrize(
    ("value", "want"),
    [
        ("127.0.0.1:8080", ("127.0.0.1", 8080)),
        ("localhost:1", ("localhost", 1)),
        ("[::1]:9000", ("::1", 9000)),
        ("127.0.0.5:80", ("127.0.0.5", 80)),
    ],
)
def test_loopback_addresses_need_no_flag(value, want):
    assert parse_http(value, allow_remote=False) == want


@pytest.mark.parametrize("value", ["0.0.0.0:8080", "192.168.1.5:8080", "rov.example:80", "[::]:8080"])
def test_anything_else_needs_allow_remote(value):
    with pytest.raises(ValueError, match="--allow-remote"):
        parse_http(value, allow_remote=False)
    assert parse_http(value, allow_remote=True)[1] > 0


@pytest.mark.parametrize("value", ["8080", "127.0.0.1:", ":8080", "127.0.0.1:http", "127.0.0.1:70000"])
def test_malformed_addresses(value):
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_http(value, allow_remote=True)


def run(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True, cwd=ROOT, timeout=60)


def test_rov_gui_refuses_a_public_address_without_the_flag():
    p = run("rov.cli", "gui", "--http", "0.0.0.0:8080")
    assert p.returncode == 2 and "--allow-remote" in p.stderr


def test_rov_run_gui_checks_the_address_before_anything_starts(tmp_path):
    p = run("rov.cli", "run", str(TRANSIT_DEMO), "--out", str(tmp_path / "r"), "--gui", "0.0.0.0:8080")
    assert p.returncode == 2 and "loopback" in p.stderr and not (tmp_path / "r").exists()


def test_python_m_rov_gui_help():
    p = run("rov.gui", "--help")
    assert p.returncode == 0 and "--http" in p.stdout and "--connect" in p.stdout and "--replay" in p.stdout
