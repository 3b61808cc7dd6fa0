"""The security configuration (common.security) without a router: rules derived from the code, the generated
files, and every kind of bad configuration refused with the file named."""

from __future__ import annotations

import datetime as dt
import json
import subprocess
import sys
from pathlib import Path

import pytest

from common import security as sec
from common.messages import (
    INJECT_KEY,
    NJORD_MODE_KEY,
    GroundTruth,
    ManualCommand,
    Sensors,
    Setpoint,
    ThrusterCommand,
    key,
)
from common.messages import Clock as ClockMsg
from tests.conftest import ROOT


@pytest.fixture(scope="module")
def tls_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return sec.init_security(tmp_path_factory.mktemp("sec") / "conf", sec.Options(mtls=True))


def publishers(grants: dict[str, sec.Grants], topic: str) -> list[str]:
    return [i for i, g in grants.items() if topic in g.publish]


def test_rules_follow_the_declarations():
    g = sec.all_grants()
    assert publishers(g, key(ThrusterCommand, "*")) == ["njord"]
    assert publishers(g, key(Setpoint, "*")) == ["frigg"]
    for m in (Sensors, GroundTruth, ClockMsg):
        assert publishers(g, key(m, "*")) == ["verdandi"]
    assert publishers(g, key(ManualCommand, "*")) == [sec.OPERATOR, sec.ENGINEER]
    assert [i for i, x in g.items() if INJECT_KEY.format(vehicle="*") in x.query] == [sec.ENGINEER]
    assert NJORD_MODE_KEY.format(vehicle="*") in g[sec.OPERATOR].query and "rov/*/njord/mode" in g["njord"].serve
    assert "rov/*/njord/mode" in g["frigg"].query  # Frigg's declared ASKS
    assert not g[sec.RECORDER].publish and not g[sec.RECORDER].query and not g[sec.OPERATOR].serve
    for s in ("verdandi", "njord", "frigg", "vslam"):  # every declared output and input, events and tokens
        cls = sec.service_class(s)
        assert {o.key("*") for o in cls.OUTPUTS} <= set(g[s].publish)
        assert {i.key("*") for i in cls.all_inputs()} <= set(g[s].subscribe)
        assert f"rov/*/{s}/events" in g[s].publish and f"rov/*/{s}/@zid/*" in g[s].tokens
    acl = sec.acl_rules(g)
    assert acl["default_permission"] == "deny" and {s["id"] for s in acl["subjects"]} == set(sec.IDENTITIES)


def test_the_docs_table_is_the_data():
    doc = (ROOT / "docs" / "security.md").read_text()
    assert sec.rules_table() in doc, "docs/security.md: regenerate the table with `rov secure rules`"


def test_a_fresh_configuration_checks_and_secrets_are_owner_only(tls_dir):
    lines = sec.check_security(tls_dir)
    assert "mutual TLS" in lines[0] and len(lines) == 1 + len(sec.IDENTITIES)
    secrets = [tls_dir / sec.DICTIONARY, tls_dir / sec.GUI_TOKEN, *tls_dir.glob("clients/*")]
    for p in [*secrets, *tls_dir.glob("tls/*-key.pem")]:
        assert p.stat().st_mode & 0o077 == 0, p


def _client(tls_dir: Path, ident: str = "njord") -> dict:
    return json.loads(sec.identity_config(tls_dir, ident).read_text())


def test_bad_client_configurations_are_refused_naming_the_file(tls_dir, tmp_path):
    where = tmp_path / "c.json5"
    good = _client(tls_dir)
    assert sec.check_client(good, where, ("njord",)) == "njord"
    cases: list[tuple[dict, str]] = []
    c = _client(tls_dir)
    c["transport"]["auth"]["usrpwd"]["user"] = "mallory"
    cases.append((c, "no access rule"))
    c = _client(tls_dir)
    del c["transport"]["auth"]
    cases.append((c, "anonymously"))
    c = _client(tls_dir)
    c["mode"] = "peer"
    cases.append((c, "client of the router"))
    c = _client(tls_dir)
    c["transport"]["link"]["tls"]["connect_certificate"] = str(tmp_path / "missing.pem")
    cases.append((c, "missing.pem does not exist"))
    c = _client(tls_dir)
    c["transport"]["link"]["tls"]["connect_private_key"] = str(tls_dir / "tls" / "frigg-key.pem")
    cases.append((c, "does not match its private key"))
    for conf, why in cases:
        with pytest.raises(sec.SecurityError, match=why) as e:
            sec.check_client(conf, where, ("njord",))
        assert str(where) in str(e.value)
    with pytest.raises(sec.SecurityError, match="frigg"):  # another identity's file
        sec.check_client(_client(tls_dir, "frigg"), where, ("njord",))


def test_an_expired_or_foreign_certificate_is_refused(tls_dir, tmp_path):
    from cryptography import x509
    from cryptography.hazmat.primitives import serialization

    ca_cert = x509.load_pem_x509_certificate((tls_dir / "tls" / "ca.pem").read_bytes())
    ca_key = serialization.load_pem_private_key((tls_dir / "tls" / "ca-key.pem").read_bytes(), None)
    k = sec._new_key()
    old = sec._cert("njord", k.public_key(), ca_cert.subject, ca_key, 1)
    old = (x509.CertificateBuilder().subject_name(old.subject).issuer_name(old.issuer).public_key(k.public_key())
           .serial_number(1).not_valid_before(dt.datetime(2020, 1, 1, tzinfo=dt.UTC))
           .not_valid_after(dt.datetime(2021, 1, 1, tzinfo=dt.UTC)).sign(ca_key, sec._sha256()))  # fmt: skip
    sec._write_cert(tmp_path / "old.pem", old)
    sec._write_key(tmp_path / "old-key.pem", k)
    c = _client(tls_dir)
    c["transport"]["link"]["tls"].update(connect_certificate=str(tmp_path / "old.pem"),
                                         connect_private_key=str(tmp_path / "old-key.pem"))  # fmt: skip
    with pytest.raises(sec.SecurityError, match="expired on 2021-01-01"):
        sec.check_client(c, tmp_path / "c.json5")
    other = sec.init_security(tmp_path / "other", sec.Options(tls=True))
    c = _client(tls_dir)
    c["transport"]["link"]["tls"].update(connect_certificate=str(other / "tls" / "njord.pem"),
                                         connect_private_key=str(other / "tls" / "njord-key.pem"))  # fmt: skip
    with pytest.raises(sec.SecurityError, match="not issued by the configured CA"):
        sec.check_client(c, tmp_path / "c.json5")


def test_rotation_changes_one_password_and_keeps_the_configuration_consistent(tmp_path):
    d = sec.init_security(tmp_path / "conf", sec.Options())
    before = _client(d, "frigg")["transport"]["auth"]["usrpwd"]["password"]
    sec.rotate_credential(d, "frigg")
    assert _client(d, "frigg")["transport"]["auth"]["usrpwd"]["password"] != before
    sec.check_security(d)
    (d / sec.DICTIONARY).write_text("frigg:x\n")
    with pytest.raises(sec.SecurityError, match="not the router's"):
        sec.check_security(d)


def test_a_service_with_a_missing_config_stops_at_start_naming_it(tmp_path):
    missing = tmp_path / "nope.json5"
    p = subprocess.run([sys.executable, "-m", "services.njord_control", "--zenoh-config", str(missing)],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)  # fmt: skip
    assert p.returncode == 2 and str(missing) in p.stderr and "not found" in p.stderr
    p = subprocess.run([sys.executable, "-m", "rov.cli", "secure", "check", str(tmp_path)], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert p.returncode == 2 and "security.json" in p.stderr
