"""A deployment's security configuration (issue 15): identities, access rules, credentials and certificates.

The access rules are data derived from the code, never typed by hand: each service's declaration
(``INPUTS``, ``OUTPUTS``, ``QUERIES``, ``ASKS`` in its ``__main__``, plus what the runner adds to every
service: events, acks or the clock, liveliness tokens, the scenario fetch) and the message registry
(common.messages: a model's ``KEY`` and ``PUBLISHER``). The router denies everything else (zenoh's
``access_control`` with ``default_permission: deny``), so a key nobody is granted is closed to all.

:func:`init_security` writes one directory: the router's configuration (JSON, which is JSON5), its
user/password dictionary, one client configuration per identity, and with TLS a CA and certificates made with
``cryptography``. :func:`check_security` and :func:`check_client` validate it; a problem is a
:class:`SecurityError` naming the file. No zenoh here: the session layer loads the files into zenoh.
"""

from __future__ import annotations

import datetime as dt
import importlib
import ipaddress
import json
import os
import secrets
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.messages import (
    FRIGG_GOAL_KEY,
    INJECT_KEY,
    LOCKSTEP_KEY,
    MODELS,
    NJORD_MODE_KEY,
    OPERATOR,
    SERVICES,
    Ack,
    Clock,
    Event,
    key,
)

#: how each service runs (``python -m <package>``); its class is in ``<package>.__main__``
SERVICE_PACKAGES = {
    "verdandi": "services.verdandi_sim",
    "njord": "services.njord_control",
    "frigg": "services.frigg_autonomy",
    "vslam": "services.vslam_obstacles",
}
#: `rov run`'s recorder and `rov monitor`: read everything, command nothing
RECORDER = "recorder"
#: the operator role plus fault injection (Verdandi's inject queryable)
ENGINEER = "engineer"
IDENTITIES = (*SERVICES, RECORDER, OPERATOR, ENGINEER)
#: the liveliness token `rov monitor` declares (Verdandi's ``--also-wait monitor``)
MONITOR_TOKEN = "monitor"

ALIVE_T = "rov/{vehicle}/{service}/alive"
IDENTITY_T = "rov/{vehicle}/{service}/@zid/{zid}"
SCENARIO_T = "rov/{vehicle}/verdandi/scenario"
ANY = "*"  # one configuration serves every vehicle id

MANIFEST = "security.json"
ROUTER_CONFIG = "router.json5"
DICTIONARY = "credentials.txt"
CLIENTS = "clients"
TLS_DIR = "tls"
#: the operator station's login secret (a bearer token; the page exchanges it for a cookie)
GUI_TOKEN = "gui-token.txt"
DEFAULT_DAYS = 365


class SecurityError(ValueError):
    """A security configuration that cannot be used; the message names the file and the problem."""


# ---------------------------------------------------------------- who may do what


@dataclass(frozen=True)
class Grants:
    """One identity's rights, as key expressions (``*`` for the vehicle). ``publish``: puts; ``subscribe``:
    subscriptions (and the samples routed to them); ``query``: gets (and their replies); ``serve``:
    queryables (the queries routed to them, and their replies); ``tokens``: liveliness tokens it declares;
    ``watch``: liveliness it subscribes to or queries."""

    identity: str
    publish: tuple[str, ...] = ()
    subscribe: tuple[str, ...] = ()
    query: tuple[str, ...] = ()
    serve: tuple[str, ...] = ()
    tokens: tuple[str, ...] = ()
    watch: tuple[str, ...] = ()
    about: str = ""


def _uniq(xs: Iterable[str]) -> tuple[str, ...]:
    return tuple(dict.fromkeys(xs))


def service_class(name: str) -> Any:
    """The service class that runs as ``python -m <package>`` (its ``__main__`` only defines it when imported)."""
    mod = importlib.import_module(f"{SERVICE_PACKAGES[name]}.__main__")
    for v in vars(mod).values():
        if isinstance(v, type) and getattr(v, "NAME", None) == name and hasattr(v, "OUTPUTS"):
            return v
    raise LookupError(f"no service class named {name!r} in {SERVICE_PACKAGES[name]}.__main__")


def service_grants(cls: Any) -> Grants:
    """A service's rights from its declaration and what the shared runner (common.service_runner) does for
    every service: events, an ack per step (a peer) or the clock (the clock owner), the peer watcher's
    subscriptions and liveliness, the duplicate check, the scenario fetch (peers)."""
    from common.service import ClockOwner
    from common.service_runner import watched_services

    name: str = cls.NAME
    owner = issubclass(cls, ClockOwner)
    publish = [o.key(ANY) for o in cls.OUTPUTS] + [key(Event, ANY, name)]
    publish.append(key(Clock, ANY) if owner else key(Ack, ANY, name))
    subscribe = [i.key(ANY) for i in cls.all_inputs()] + [key(Event, ANY, s) for s in watched_services(cls)]
    # peers: the scenario fetch and the clock watch's question (common.lockstep.ClockWatch)
    query = [k.format(vehicle=ANY) for k in cls.ASKS]
    query += [] if owner else [SCENARIO_T.format(vehicle=ANY), LOCKSTEP_KEY.format(vehicle=ANY)]
    serve = [q.key.format(vehicle=ANY) for q in cls.QUERIES] + ([LOCKSTEP_KEY.format(vehicle=ANY)] if owner else [])
    return Grants(
        identity=name,
        publish=_uniq(publish),
        subscribe=_uniq(subscribe),
        query=_uniq(query),
        serve=_uniq(serve),
        tokens=(ALIVE_T.format(vehicle=ANY, service=name), IDENTITY_T.format(vehicle=ANY, service=name, zid=ANY)),
        watch=(ALIVE_T.format(vehicle=ANY, service=ANY), IDENTITY_T.format(vehicle=ANY, service=ANY, zid=ANY)),
        about=cls.DESCRIPTION,
    )


def _operator_publishes() -> tuple[str, ...]:
    """Topics the registry says a person publishes (``Message.PUBLISHER == OPERATOR``)."""
    return tuple(key(m, ANY) for m in MODELS if m.PUBLISHER == OPERATOR)


def all_grants() -> dict[str, Grants]:
    """Every identity's rights: the services' from their code, the others' from the roles they play."""
    out = {s: service_grants(service_class(s)) for s in SERVICES}
    everything = ("rov/**",)
    alive = ALIVE_T.format(vehicle=ANY, service=ANY)
    out[RECORDER] = Grants(
        RECORDER, subscribe=everything, tokens=(ALIVE_T.format(vehicle=ANY, service=MONITOR_TOKEN),), watch=(alive,),
        about="rov run's recorder and rov monitor: reads everything, commands nothing",
    )  # fmt: skip
    op_queries = tuple(k.format(vehicle=ANY) for k in (NJORD_MODE_KEY, FRIGG_GOAL_KEY, SCENARIO_T))
    op_tokens = (IDENTITY_T.format(vehicle=ANY, service=OPERATOR, zid=ANY),)
    out[OPERATOR] = Grants(
        OPERATOR, publish=_operator_publishes(), subscribe=everything, query=op_queries, tokens=op_tokens,
        watch=(alive,), about="the operator station (rov gui): watches, switches modes, changes goals, drives",
    )  # fmt: skip
    inject = INJECT_KEY.format(vehicle=ANY)
    out[ENGINEER] = Grants(
        ENGINEER, publish=_operator_publishes(), subscribe=everything, query=(*op_queries, inject),
        tokens=op_tokens, watch=(alive,), about="the operator's rights and run-time fault injection",
    )  # fmt: skip
    return out


def acl_rules(grants: dict[str, Grants]) -> dict[str, Any]:
    """zenoh's ``access_control`` section: default deny; per identity, one rule per kind of right, each
    naming the zenoh messages and flows that right needs at the router (a subscription is the declaration
    coming in and the samples going out, a query is the query in and its replies out, and so on)."""
    kinds: dict[str, tuple[list[str], list[str], list[str]]] = {
        # right: (messages allowed in from the identity, messages allowed out to it)
        "publish": (["put", "delete"], [], []),
        "subscribe": (["declare_subscriber"], ["put", "delete"], []),
        "query": (["query"], ["reply"], []),
        "serve": (["declare_queryable", "reply"], ["query"], []),
        "tokens": (["liveliness_token"], [], []),
        "watch": (["declare_liveliness_subscriber", "liveliness_query"], ["liveliness_token", "reply"], []),
    }
    rules: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    for ident, g in grants.items():
        ids: list[str] = []
        for kind, (ingress, egress, _) in kinds.items():
            keys = list(getattr(g, kind))
            if not keys:
                continue
            for flow, msgs in (("ingress", ingress), ("egress", egress)):
                if msgs:
                    rid = f"{ident}-{kind}-{flow}"
                    rules.append({"id": rid, "messages": msgs, "flows": [flow], "permission": "allow",
                                  "key_exprs": keys})  # fmt: skip
                    ids.append(rid)
        subjects.append({"id": ident, "usernames": [ident]})
        policies.append({"id": ident, "rules": ids, "subjects": [ident]})
    # route discovery: every client may learn where subscribers and queryables are (declarations carry no
    # data); without it a declared publisher may never learn that anyone listens
    rules.append({"id": "routes-egress", "messages": ["declare_subscriber", "declare_queryable"], "flows": ["egress"],
                  "permission": "allow", "key_exprs": ["rov/**"]})  # fmt: skip
    policies.append({"id": "routes", "rules": ["routes-egress"], "subjects": list(grants)})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def rules_table(grants: dict[str, Grants] | None = None) -> str:
    """The rules as a Markdown table (docs/security.md is checked against it)."""
    grants = grants or all_grants()

    def cell(keys: tuple[str, ...]) -> str:
        return "<br>".join(f"`{k}`" for k in keys) or "-"

    lines = [
        "| identity | may publish | may subscribe | may query | may serve | liveliness tokens |",
        "|---|---|---|---|---|---|",
    ]
    for g in grants.values():
        lines.append(f"| **{g.identity}** | {cell(g.publish)} | {cell(g.subscribe)} | {cell(g.query)} | "
                     f"{cell(g.serve)} | {cell(g.tokens)} |")  # fmt: skip
    return "\n".join(lines)


# ---------------------------------------------------------------- certificates


def _cryptography() -> Any:
    try:
        import cryptography  # noqa: F401
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise SecurityError(f"TLS needs the 'cryptography' package: {exc}") from None
    from cryptography import x509

    return x509


def _new_key() -> Any:
    from cryptography.hazmat.primitives.asymmetric import ec

    return ec.generate_private_key(ec.SECP256R1())


def _write_key(path: Path, k: Any) -> None:
    from cryptography.hazmat.primitives import serialization

    pem = k.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    _write_secret(path, pem)


def _write_secret(path: Path, data: bytes | str) -> None:
    """Owner-only from the start (a secret never exists world-readable, even briefly)."""
    raw = data.encode() if isinstance(data, str) else data
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(raw)


def _cert(
    subject_cn: str, pub: Any, issuer: Any, issuer_key: Any, days: int, ca: bool = False,
    dns: tuple[str, ...] = (), ips: tuple[str, ...] = (), server: bool = False,
) -> Any:  # fmt: skip
    x509 = _cryptography()
    from cryptography.hazmat.primitives import hashes
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = dt.datetime.now(dt.UTC)
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject_cn)])
    b = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(issuer or name)
        .public_key(pub)
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True)
    )
    if ca:
        b = b.add_extension(x509.KeyUsage(False, False, False, False, False, True, True, False, False), critical=True)
    else:
        sans: list[Any] = [x509.DNSName(d) for d in dns] + [x509.IPAddress(ipaddress.ip_address(i)) for i in ips]
        if sans:
            b = b.add_extension(x509.SubjectAlternativeName(sans), critical=False)
        usage = ExtendedKeyUsageOID.SERVER_AUTH if server else ExtendedKeyUsageOID.CLIENT_AUTH
        b = b.add_extension(x509.ExtendedKeyUsage([usage]), critical=False)
    return b.sign(issuer_key, hashes.SHA256())


def _sha256() -> Any:
    from cryptography.hazmat.primitives import hashes

    return hashes.SHA256()


def _write_cert(path: Path, cert: Any) -> None:
    from cryptography.hazmat.primitives import serialization

    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def make_ca(tls: Path, days: int) -> tuple[Any, Any]:
    """A new CA in ``tls``: ca.pem (shared with everyone) and ca-key.pem (owner-only; keep it offline)."""
    k = _new_key()
    c = _cert("rov-autonomy CA", k.public_key(), None, k, days, ca=True)
    _write_key(tls / "ca-key.pem", k)
    _write_cert(tls / "ca.pem", c)
    return c, k


def issue_cert(tls: Path, name: str, ca: tuple[Any, Any], days: int, hosts: tuple[str, ...] = (),
               server: bool = False) -> tuple[Path, Path]:  # fmt: skip
    """``name``.pem and ``name``-key.pem signed by ``ca``; a server's names (DNS or IP) in its SAN."""
    ca_cert, ca_key = ca
    k = _new_key()
    ips = tuple(h for h in hosts if _is_ip(h))
    dns = tuple(h for h in hosts if not _is_ip(h))
    c = _cert(name, k.public_key(), ca_cert.subject, ca_key, days, dns=dns, ips=ips, server=server)
    _write_key(tls / f"{name}-key.pem", k)
    _write_cert(tls / f"{name}.pem", c)
    return tls / f"{name}.pem", tls / f"{name}-key.pem"


def _is_ip(h: str) -> bool:
    try:
        ipaddress.ip_address(h)
        return True
    except ValueError:
        return False


# ---------------------------------------------------------------- writing a configuration


@dataclass
class Options:
    """What `rov secure init` was asked for."""

    tls: bool = False
    mtls: bool = False
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    #: names the router is reached by (its certificate's SAN)
    hosts: tuple[str, ...] = ("localhost", "127.0.0.1", "router")
    days: int = DEFAULT_DAYS
    #: the directory as the processes will see it (e.g. a container mount); default: where it is written
    mount: str | None = None


def _default_endpoints(o: Options) -> tuple[list[str], list[str]]:
    proto = "tls" if o.tls else "tcp"
    listen = o.listen or [f"{proto}/127.0.0.1:7447"]
    connect = o.connect or [f"{proto}/localhost:7447" if o.tls else "tcp/127.0.0.1:7447"]
    return listen, connect


def _tls_section(root: str, o: Options, cert: str | None, key_: str | None, listen: bool) -> dict[str, Any]:
    t: dict[str, Any] = {"root_ca_certificate": f"{root}/{TLS_DIR}/ca.pem", "enable_mtls": o.mtls}
    if listen:
        t.update(listen_certificate=cert, listen_private_key=key_)
    else:
        t["verify_name_on_connect"] = True
        if o.mtls:
            t.update(connect_certificate=cert, connect_private_key=key_)
    return t


def client_config(ident: str, password: str, root: str, o: Options, connect: list[str]) -> dict[str, Any]:
    """An identity's zenoh client configuration (JSON, a subset of JSON5)."""
    c: dict[str, Any] = {
        "mode": "client",
        "connect": {"endpoints": connect},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": ident, "password": password}}},
    }
    if o.tls:
        tls = _tls_section(root, o, f"{root}/{TLS_DIR}/{ident}.pem", f"{root}/{TLS_DIR}/{ident}-key.pem", False)
        c["transport"]["link"] = {"tls": tls}
    return c


def init_security(directory: str | Path, o: Options) -> Path:
    """Write a new configuration into ``directory`` (created; existing credentials there are replaced)."""
    d = Path(directory).resolve()
    if o.mtls:
        o.tls = True
    for p in (d, d / CLIENTS) + ((d / TLS_DIR,) if o.tls else ()):
        p.mkdir(parents=True, exist_ok=True)
    root = o.mount or str(d)
    listen, connect = _default_endpoints(o)
    grants = all_grants()
    passwords = {i: secrets.token_urlsafe(24) for i in grants}
    _write_secret(d / DICTIONARY, "".join(f"{i}:{pw}\n" for i, pw in passwords.items()))
    router: dict[str, Any] = {
        "mode": "router",
        "listen": {"endpoints": listen},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": f"{root}/{DICTIONARY}"}}},
        "access_control": acl_rules(grants),
    }
    if o.tls:
        ca = make_ca(d / TLS_DIR, o.days)
        issue_cert(d / TLS_DIR, "router", ca, o.days, o.hosts, server=True)
        for i in grants:
            issue_cert(d / TLS_DIR, i, ca, o.days)
        router["transport"]["link"] = {"tls": _tls_section(root, o, f"{root}/{TLS_DIR}/router.pem",
                                                           f"{root}/{TLS_DIR}/router-key.pem", True)}  # fmt: skip
    (d / ROUTER_CONFIG).write_text(json.dumps(router, indent=2) + "\n")
    for i, pw in passwords.items():
        _write_secret(d / CLIENTS / f"{i}.json5", json.dumps(client_config(i, pw, root, o, connect), indent=2) + "\n")
    _write_secret(d / GUI_TOKEN, secrets.token_urlsafe(24) + "\n")
    manifest = {
        "version": 1, "tls": o.tls, "mtls": o.mtls, "listen": listen, "connect": connect,
        "identities": {i: f"{CLIENTS}/{i}.json5" for i in grants},
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }  # fmt: skip
    (d / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return d


def identity_config(directory: str | Path, ident: str) -> Path:
    """The client configuration file of ``ident`` in a configuration directory."""
    return Path(directory) / CLIENTS / f"{ident}.json5"


def rotate_credential(directory: str | Path, ident: str) -> None:
    """A new password for ``ident``: its client configuration and the router's dictionary (restart the router
    and that client to apply it)."""
    d = Path(directory)
    path = identity_config(d, ident)
    conf = _read_json(path)
    pw = secrets.token_urlsafe(24)
    conf["transport"]["auth"]["usrpwd"]["password"] = pw
    entries = _read_dictionary(d / DICTIONARY)
    if ident not in entries:
        raise SecurityError(f"{d / DICTIONARY}: no entry for {ident!r}")
    entries[ident] = pw
    _write_secret(d / DICTIONARY, "".join(f"{i}:{p}\n" for i, p in entries.items()))
    _write_secret(path, json.dumps(conf, indent=2) + "\n")


# ---------------------------------------------------------------- validating


def _read_json(path: Path) -> dict[str, Any]:
    """Our generated files are JSON; a hand-edited JSON5 file is parsed by zenoh in the session layer."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise SecurityError(f"{path}: no such file") from None
    except OSError as exc:
        raise SecurityError(f"{path}: cannot read it: {exc.strerror or exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SecurityError(f"{path}: not valid JSON5 as written by rov secure init: {exc}") from None
    if not isinstance(data, dict):
        raise SecurityError(f"{path}: not an object")
    return data


def _read_dictionary(path: Path) -> dict[str, str]:
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise SecurityError(f"{path}: cannot read the credential dictionary: {exc.strerror or exc}") from None
    out: dict[str, str] = {}
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        user, sep, pw = line.partition(":")
        if not sep or not user or not pw:
            raise SecurityError(f"{path}:{n}: expected user:password")
        out[user] = pw
    return out


def _get(conf: dict[str, Any], path: str) -> Any:
    cur: Any = conf
    for part in path.split("/"):
        if not isinstance(cur, dict) or part not in cur:
            return None
        cur = cur[part]
    return cur


def _load_cert(path: str, where: Path, what: str) -> Any:
    x509 = _cryptography()
    p = Path(path)
    if not p.is_file():
        raise SecurityError(f"{where}: {what} {p} does not exist")
    try:
        return x509.load_pem_x509_certificate(p.read_bytes())
    except (OSError, ValueError) as exc:
        raise SecurityError(f"{where}: {what} {p} is not a PEM certificate: {exc}") from None


def _load_key(path: str, where: Path, what: str) -> Any:
    from cryptography.hazmat.primitives import serialization

    p = Path(path)
    if not p.is_file():
        raise SecurityError(f"{where}: {what} {p} does not exist")
    try:
        return serialization.load_pem_private_key(p.read_bytes(), None)
    except (OSError, ValueError, TypeError) as exc:
        raise SecurityError(f"{where}: {what} {p} is not an unencrypted PEM private key: {exc}") from None


def _check_pair(cert_path: str, key_path: str, ca: Any, where: Path) -> None:
    """The certificate matches its key, is valid now, and was signed by the configured CA."""
    from cryptography.hazmat.primitives import serialization

    cert = _load_cert(cert_path, where, "certificate")
    k = _load_key(key_path, where, "private key")
    fmt = (serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    if cert.public_key().public_bytes(*fmt) != k.public_key().public_bytes(*fmt):
        raise SecurityError(f"{where}: certificate {cert_path} does not match its private key {key_path}")
    now = dt.datetime.now(dt.UTC)
    if cert.not_valid_after_utc < now:
        when = f"{cert.not_valid_after_utc:%Y-%m-%d %H:%M} UTC"
        raise SecurityError(f"{where}: certificate {cert_path} expired on {when}")
    if cert.not_valid_before_utc > now:
        raise SecurityError(f"{where}: certificate {cert_path} is not valid before {cert.not_valid_before_utc} UTC")
    if ca is not None:
        try:
            cert.verify_directly_issued_by(ca)
        except (ValueError, TypeError) as exc:
            raise SecurityError(f"{where}: certificate {cert_path} was not issued by the configured CA: "
                                f"{exc}") from None  # fmt: skip
        except Exception as exc:  # cryptography's InvalidSignature
            raise SecurityError(f"{where}: certificate {cert_path} was not issued by the configured CA "
                                f"({type(exc).__name__})") from None  # fmt: skip


def _check_tls(tls: dict[str, Any], where: Path, side: str) -> None:
    ca = None
    if tls.get("root_ca_certificate"):
        ca = _load_cert(tls["root_ca_certificate"], where, "root_ca_certificate")
        if ca.not_valid_after_utc < dt.datetime.now(dt.UTC):
            raise SecurityError(f"{where}: CA certificate {tls['root_ca_certificate']} expired")
    cert, k = tls.get(f"{side}_certificate"), tls.get(f"{side}_private_key")
    if bool(cert) != bool(k):
        raise SecurityError(f"{where}: transport/link/tls needs both {side}_certificate and {side}_private_key")
    if cert:
        _check_pair(cert, k, ca, where)
    if side == "connect" and tls.get("enable_mtls") and not cert:
        raise SecurityError(f"{where}: enable_mtls is set but no connect_certificate/connect_private_key")
    if side == "listen" and not cert:
        raise SecurityError(f"{where}: TLS is configured but listen_certificate/listen_private_key are missing")


def check_client(conf: dict[str, Any], where: Path, expect: Iterable[str] | None = None) -> str:
    """Validate a client configuration (as a dict); return its identity (the usrpwd user). ``expect``: the
    identities this program may hold (a service: its own name)."""
    mode = conf.get("mode", "peer")
    if mode != "client":
        raise SecurityError(f"{where}: mode is {mode!r}: a secured service must be a client of the router")
    up = _get(conf, "transport/auth/usrpwd") or {}
    user, pw = up.get("user"), up.get("password")
    if not user or not pw:
        raise SecurityError(f"{where}: no transport/auth/usrpwd user and password: it would connect anonymously")
    if user not in IDENTITIES:
        raise SecurityError(f"{where}: identity {user!r} has no access rule (known: {', '.join(IDENTITIES)})")
    allowed = tuple(expect or ())
    if allowed and user not in allowed:
        raise SecurityError(f"{where}: this configuration is {user!r}'s; this program runs as {' or '.join(allowed)}")
    eps = _get(conf, "connect/endpoints") or []
    tls = _get(conf, "transport/link/tls")
    if any(str(e).startswith(("tls/", "quic/")) for e in eps) and not (tls and tls.get("root_ca_certificate")):
        raise SecurityError(f"{where}: a TLS endpoint but no transport/link/tls/root_ca_certificate")
    if tls:
        _check_tls(tls, where, "connect")
    return str(user)


def check_router(conf: dict[str, Any], where: Path) -> dict[str, str]:
    """Validate a router configuration; return its credential dictionary."""
    if conf.get("mode") != "router":
        raise SecurityError(f"{where}: mode is {conf.get('mode')!r}, not 'router'")
    acl = conf.get("access_control") or {}
    if not acl.get("enabled") or acl.get("default_permission") != "deny":
        raise SecurityError(f"{where}: access_control must be enabled with default_permission 'deny'")
    dict_file = _get(conf, "transport/auth/usrpwd/dictionary_file")
    if not dict_file:
        raise SecurityError(f"{where}: no transport/auth/usrpwd/dictionary_file: anyone could connect")
    creds = _read_dictionary(Path(dict_file))
    named = {u for s in acl.get("subjects", []) for u in s.get("usernames", [])}
    for u in creds:
        if u not in named:
            raise SecurityError(f"{where}: credential {u!r} in {dict_file} has no access rule")
    tls = _get(conf, "transport/link/tls")
    eps = _get(conf, "listen/endpoints") or []
    if any(str(e).startswith("tls/") for e in eps) and not tls:
        raise SecurityError(f"{where}: a TLS listen endpoint but no transport/link/tls section")
    if tls:
        _check_tls(tls, where, "listen")
    return creds


def check_security(directory: str | Path) -> list[str]:
    """`rov secure check`: every file of a configuration directory, and that they agree; the lines of a
    report. Raises SecurityError at the first problem."""
    d = Path(directory)
    if not d.is_dir():
        raise SecurityError(f"{d}: not a directory")
    manifest = _read_json(d / MANIFEST)
    creds = check_router(_read_json(d / ROUTER_CONFIG), d / ROUTER_CONFIG)
    link = "mutual TLS" if manifest.get("mtls") else "TLS" if manifest.get("tls") else "plain TCP"
    out = [f"{d / ROUTER_CONFIG}: router, {len(creds)} credentials, access control default deny, {link}"]
    grants = all_grants()
    for ident, rel in manifest.get("identities", {}).items():
        p = d / rel
        conf = _read_json(p)
        user = check_client(conf, p, (ident,))
        if ident not in grants:
            raise SecurityError(f"{p}: identity {ident!r} has no access rule")
        if creds.get(user) != conf["transport"]["auth"]["usrpwd"]["password"]:
            raise SecurityError(f"{p}: its password is not the router's for {user!r} ({d / DICTIONARY})")
        out.append(f"{p}: {user} ok")
    missing = [i for i in grants if i not in manifest.get("identities", {})]
    if missing:
        raise SecurityError(f"{d / MANIFEST}: no client configuration for {', '.join(missing)}")
    return out


def security_dir_of(config_path: str | Path) -> Path | None:
    """The configuration directory a client configuration belongs to (its manifest one level up), if any."""
    d = Path(config_path).resolve().parent.parent
    return d if (d / MANIFEST).is_file() else None
