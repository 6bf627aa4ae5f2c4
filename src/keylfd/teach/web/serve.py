"""Serving the teaching page: the viser server, the token gate in front of it, and the URLs to print.

On 127.0.0.1 viser serves the page itself.  On any other address viser
listens on a loopback port of its own behind the :class:`~keylfd.teach.web.gate.TokenGate`;
that loopback port answers only requests carrying a per-run secret header that
only the gate sends (:data:`GATE_HEADER`), so another account on the same
machine cannot walk around the token through it.  viser 1.1.1 has no hook for
that: while the server is being created, the ``websockets`` ``serve`` that
viser calls is wrapped so that its request check runs first.  viser's start-up
banner, which names that loopback port, is not printed; :func:`page_urls`
gives the addresses to open instead (for 0.0.0.0 / :: the machine's host name
and addresses, not the wildcard address nobody can open).
"""

from __future__ import annotations

import contextlib
import hmac
import io
import ipaddress
import secrets
import socket
from collections.abc import Iterator
from typing import Any

#: The header the gate sends to viser's loopback port with the per-run secret.
GATE_HEADER = "X-Keylfd-Gate"

#: The port the UI is served on unless ``--port`` says otherwise.
DEFAULT_PORT = 8080


@contextlib.contextmanager
def _viser_behind_gate(secret: str | None) -> Iterator[None]:
    """While viser starts: no banner on stdout, and (with a secret) its server checks GATE_HEADER first."""
    import websockets.asyncio.server as ws_server

    original = ws_server.serve

    def guarded(handler: Any, *args: Any, process_request: Any = None, **kwargs: Any) -> Any:
        def check(connection: Any, request: Any) -> Any:
            given = request.headers.get(GATE_HEADER, "")
            if not hmac.compare_digest(given.encode(), secret.encode()):
                return connection.respond(403,
                                          "Forbidden: open the keylfd teaching UI through its token gate\n")
            return None if process_request is None else process_request(connection, request)

        return original(handler, *args, process_request=check, **kwargs)

    if secret is not None:
        ws_server.serve = guarded
    try:
        # The banner (viser's loopback URLs) goes to a buffer; keylfd prints the page's own URL.
        with contextlib.redirect_stdout(io.StringIO()):
            yield
    finally:
        ws_server.serve = original


def open_server(host: str, port: int, token: str | None) -> tuple[Any, Any, int]:
    """Start viser (and, with a token, the gate in front of it); returns (viser server, gate or None, port).

    Parameters
    ----------
    host, port : str, int
        Where the page is served (port 0: any free port).
    token : str or None
        None serves on 127.0.0.1 directly; else the gate on ``host`` asks for this token.
    """
    import viser

    from keylfd.teach.web.gate import TokenGate

    secret = None if token is None else secrets.token_urlsafe(24)
    with _viser_behind_gate(secret):
        server = viser.ViserServer(host="127.0.0.1", port=0 if token is not None else port,
                                   label="keylfd teaching", verbose=False)
    if token is None:
        return server, None, server.get_port()
    gate = TokenGate(host, port, server.get_port(), token, upstream_headers={GATE_HEADER: secret})
    try:
        gate.start()
    except BaseException:
        server.stop()
        raise
    return server, gate, gate.port


def _machine_addresses() -> list[str]:
    """This machine's host name, then its non-loopback IP addresses (as far as the resolver knows them)."""
    name = socket.gethostname()
    found: list[str] = []
    try:
        infos = socket.getaddrinfo(name, None, type=socket.SOCK_STREAM)
    except OSError:
        infos = []
    for *_, addr in infos:
        ip = ipaddress.ip_address(addr[0].split("%")[0])
        if not ip.is_loopback and str(ip) not in found:
            found.append(str(ip))
    return [name, *found]


def page_urls(host: str, port: int, token: str | None) -> list[str]:
    """URLs of the page one can open: for a wildcard ``host`` one per name/address of this machine."""
    hosts = _machine_addresses() if host in ("0.0.0.0", "::") else [host]
    query = "" if token is None else f"?token={token}"
    return [f"http://{f'[{h}]' if ':' in h else h}:{port}/{query}" for h in hosts]
