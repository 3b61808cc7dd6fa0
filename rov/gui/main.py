"""`rov gui` / `python -m rov.gui`: the operator station, a zenoh client like the services (``--connect``,
``--vehicle``, env vars) serving the page on ``--http 127.0.0.1:8080``. Anything but a loopback address
needs ``--allow-remote``: the page can drive the vehicle."""

from __future__ import annotations

import argparse
import os
import socket
import sys
import threading
from pathlib import Path

from common.session import add_zenoh_args, is_loopback_host, setup_logging, watch_parent
from rov.gui.state import DEADMAN_S

DEFAULT_HTTP = "127.0.0.1:8080"


def add_gui_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--http",
        default=DEFAULT_HTTP,
        metavar="HOST:PORT",
        help=f"address to serve the page on (default {DEFAULT_HTTP}); a non-loopback host needs --allow-remote",
    )
    p.add_argument(
        "--allow-remote",
        action="store_true",
        help="allow serving on a non-loopback address (anyone who reaches it can command the vehicle)",
    )
    p.add_argument("--view-only", action="store_true", help="watch only: every command is refused (403)")
    p.add_argument("--replay", metavar="MCAP", help="play a finished run's mission.mcap instead of a live system")
    p.add_argument("--rate-hz", type=float, default=10.0, help="state updates per second to each page (default 10)")
    p.add_argument(
        "--deadman-s",
        type=float,
        default=float(os.environ.get("ROV_GUI_DEADMAN_S", DEADMAN_S)),
        help=f"manual control is lost after this long without a keep-alive from the page (env ROV_GUI_DEADMAN_S; "
        f"default {DEADMAN_S})",
    )
    p.add_argument(
        "--login-token-file",
        metavar="FILE",
        default=os.environ.get("ROV_GUI_TOKEN_FILE") or None,
        help="users log in with the token in FILE before the page shows or commands anything (env "
        "ROV_GUI_TOKEN_FILE; default with --zenoh-config from `rov secure init`: its gui-token.txt)",
    )
    add_zenoh_args(p)


def login_token(a: argparse.Namespace) -> str | None:
    """The station's login token: ``--login-token-file``, else the secured deployment's own (beside the
    operator's client configuration). A secured station never opens without one. ValueError naming the file."""
    from common.security import GUI_TOKEN, security_dir_of

    path = a.login_token_file
    if path is None and getattr(a, "zenoh_config", None):
        d = security_dir_of(a.zenoh_config)
        if d is None:
            raise ValueError(f"{a.zenoh_config}: not in a `rov secure init` directory; give --login-token-file")
        path = str(d / GUI_TOKEN)
    if path is None:
        return None
    try:
        token = Path(path).read_text().strip()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the login token: {exc.strerror or exc}") from None
    if len(token) < 16:
        raise ValueError(f"{path}: the login token is shorter than 16 characters")
    return token


def parse_http(value: str, allow_remote: bool) -> tuple[str, int]:
    """'HOST:PORT' -> (host, port); ValueError for a bad value or a non-loopback host without the flag."""
    host, sep, port_s = value.rpartition(":")
    if not sep or not host or not port_s.isdigit() or not 0 <= int(port_s) <= 65535:
        raise ValueError(f"--http {value!r}: expected HOST:PORT, e.g. {DEFAULT_HTTP}")
    host = host.strip("[]")
    if not is_loopback_host(host) and not allow_remote:
        raise ValueError(
            f"--http {value!r} is not a loopback address: anyone who reaches it could command the vehicle; "
            "add --allow-remote to serve it there"
        )
    return host, int(port_s)


def run(a: argparse.Namespace) -> int:
    log = setup_logging("gui")
    try:
        host, port = parse_http(a.http, a.allow_remote)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not a.rate_hz > 0:
        print(f"error: --rate-hz must be > 0, got {a.rate_hz}", file=sys.stderr)
        return 2
    if not 0 < a.deadman_s <= 5:
        print(f"error: --deadman-s must be in (0, 5], got {a.deadman_s}", file=sys.stderr)
        return 2
    try:
        token = None if a.replay else login_token(a)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    import uvicorn
    import zenoh

    from rov.gui.server import Auth, Station, create_app

    if a.replay:
        from rov.gui.replay import ReplayError, ReplaySource

        try:
            source = ReplaySource(a.replay, a.vehicle)
        except ReplayError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    else:
        from common.security import SecurityError
        from rov.gui.bridge import LiveBridge

        try:
            source = LiveBridge(a, commands=not a.view_only)
        except SecurityError as exc:
            print(f"error: security configuration: {exc}", file=sys.stderr)
            return 2
        except zenoh.ZError as exc:
            print(f"error: cannot open a zenoh session: {exc}", file=sys.stderr)
            return 1
    app = create_app(Station(source, rate_hz=a.rate_hz, deadman_s=a.deadman_s), Auth(token))
    config = uvicorn.Config(
        app,
        host=host,
        port=port,
        log_level="warning",
        timeout_graceful_shutdown=1,
        ws_ping_interval=5,
        ws_ping_timeout=5,
    )
    server = uvicorn.Server(config)
    stop = threading.Event()
    if watch_parent(stop, log):  # started by `rov run --gui`: stop with it

        def follow() -> None:
            stop.wait()
            server.should_exit = True

        threading.Thread(target=follow, daemon=True).start()
    try:  # bind before saying where: a port in use is an error now, not after the URL was printed
        sock = bind(host, port)
    except OSError as exc:
        print(f"error: cannot serve on {a.http}: {exc.strerror or exc}", file=sys.stderr)
        source.close()
        return 1
    shown = f"[{host}]" if ":" in host else host
    what = f"replay of {a.replay}" if a.replay else f"vehicle {a.vehicle}"
    print(f"operator station: http://{shown}:{sock.getsockname()[1]}/ ({what}"
          + (", log in with the operator token" if token else "") + ")", flush=True)  # fmt: skip
    try:
        server.run(sockets=[sock])
    except SystemExit as exc:  # uvicorn gives up on a startup failure
        return int(exc.code or 1)
    return 0


def bind(host: str, port: int) -> socket.socket:
    """The listening socket uvicorn serves on (IPv4 or IPv6 by the host's form)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    sock.set_inheritable(True)
    return sock


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="rov gui", description=__doc__.split("\n\n")[0])
    add_gui_arguments(p)
    return run(p.parse_args(argv))
